# Joint torques of the PT1300 split as in the paper's eq (7):
# total = inertial + coriolis + gravity, N*m, one entry per joint in the order of `name`.
std_msgs/Header header
string[] name
float64[] total
float64[] inertial    # M(q) qdd
float64[] coriolis    # centrifugal + Coriolis (quadratic in the joint velocities)
float64[] gravity
