# The torque each joint must deliver, split by cause, N*m, one entry per joint in the order of
# `name`: total = inertial + coriolis + gravity + rotor_inertia + friction. The first three are
# the rigid-body split of the paper's eq (7); the last two are the drive train (zero when the
# node runs with include_drive false or the robot YAML has no drive: section).
std_msgs/Header header
string[] name
float64[] total
float64[] inertial       # M(q) qdd, the arm's rigid bodies
float64[] coriolis       # centrifugal + Coriolis (quadratic in the joint velocities)
float64[] gravity        # with the payload
float64[] rotor_inertia  # N^2 J_m qdd: the motors' rotors reflected through the gears
float64[] friction       # viscous qd + Coulomb tanh(qd / friction_band), joint side
