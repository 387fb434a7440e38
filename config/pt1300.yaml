# PT1300 palletizing robot: the model the Kane core, the node and the validation engines all read.
#
# ASSUMED VALUES. The paper (Zhang et al. 2013, J. Shandong Univ. Sci. Tech. 32(2):79-84) gives the
# structure and the equations but no masses, inertias or link lengths. Every number below is an
# assumed reference value, not a measurement of a real PT1300 (pt1300 identify measures them).
#
# Units: SI (m, kg, kg*m^2, s, N*m) and radians. Numbers may be written as small expressions over
# the geometry symbols and the constants `pi` and `deg` (e.g. `0.45*l1`, `-90*deg`); they are
# evaluated by a restricted arithmetic parser (numbers, names, + - * / **, parentheses), never eval().
#
# Frames (see docs/MODEL.md):
#   base: z up, origin on the waist axis at the height reference of d0.
#   turret: the base frame turned by q1 about z; unit vectors e_r (radial), e_t (tangential), e_z.
#   arm plane: (r, z) coordinates in the turret frame. u(q) = cos(q) e_r + sin(q) e_z is the direction
#   at angle q above the horizontal, w(q) = -sin(q) e_r + cos(q) e_z its in-plane normal.
name: PT1300
gravity: 9.80665          # m/s^2, acts along -z

# The paper's D-H symbols, eq (2)-(4). x = cos(q1) (l0 + l1 cos q2 + l2 cos q3 + l3),
# z = d0 + l1 sin q2 + l2 sin q3 - d3 - d4.
geometry:
  l0: 0.30                # waist axis -> shoulder axis, horizontal
  l1: 1.28                # main arm, shoulder -> elbow
  l2: 1.35                # forearm, elbow -> wrist
  l3: 0.26                # wrist -> TCP, horizontal (flange kept level)
  d0: 0.80                # base reference -> shoulder axis, vertical
  d3: 0.247               # wrist -> flange, vertical drop
  d4: 0.0                 # tool offset below the flange
  r_c: 0.40               # forearm-drive crank length = forearm rear extension (parallelogram)

joints:
  names: [joint_1, joint_2, joint_3, joint_4]
  # q1 waist, q2 main arm above horizontal, q3 forearm above horizontal (= drive crank angle,
  # paper's theta_2'), q4 wrist yaw. D-H theta_3 = q3 - q2.
  position_lower: [-pi, 30*deg, -90*deg, -2*pi]
  position_upper: [pi, 140*deg, 45*deg, 2*pi]
  elbow_lower: -175*deg   # limits on q3 - q2 (the parallelogram's interior angle)
  elbow_upper: -10*deg
  # A pose the robot must reach inside its limits (the paper's start point): a geometry or a set
  # of limits that cannot reach it is refused at load time, naming this field.
  home_pose: [1.8, 0.0, 0.8, 0.0]            # [x, y, z, yaw], m and rad
  velocity: [2.27, 2.27, 2.27, 5.2]          # rad/s, joint side
  effort: [8000.0, 14000.0, 14000.0, 1500.0]  # N*m, joint side

# The payload is held by the gripper: a body in the tool frame at the TCP (yaws with q1 + q4).
# Default as the paper: a point mass. `payload_mass=` in the API overrides the mass only.
payload:
  mass: 300.0
  com: [0.0, 0.0, 0.0]        # in the tool frame, m
  inertia: [0.0, 0.0, 0.0]    # about the COM, tool axes, kg*m^2 (diagonal, or 3x3)

model: full                   # default body set

body_sets:
  # As the paper (section 2.1): wrist ignored, end effector and payload fixed at the forearm end.
  paper: [main_arm, forearm, drive_crank, drive_link, end_effector]
  full: [turret, main_arm, forearm, drive_crank, drive_link, lower_levelling_rod, levelling_plate,
         upper_levelling_rod, wrist_housing, flange_gripper]

# A body is data: mass, COM and inertia in its own frame, and how its frame follows the joints.
#   orientation: main_arm (pitches with q2) | forearm (pitches with q3) | level (turret only) |
#                tool (yaws with q1 + q4).
#     Pitching frames: x = u(q), y = e_t (the joint axis direction), z = w(q).
#     level: x = e_r, y = e_t, z = e_z.   tool: level turned by q4 about z.
#   origin: frame origin in the arm plane = point + main_arm * u(q2) + forearm * u(q3), with
#     point = [r, z] (m) in the turret frame and main_arm/forearm lengths in m (default 0).
#   com: [x, y, z] in the body frame (m).   inertia: about the COM in body axes, [Ixx, Iyy, Izz]
#     or a 3x3 matrix (kg*m^2).
# Adding a body is adding an entry here and naming it in a body set: no code changes.
bodies:
  turret:
    mass: 700.0
    orientation: level
    origin: {point: [0.0, 0.0]}
    com: [0.0, 0.0, 0.5*d0]
    inertia: [60.0, 60.0, 90.0]
  main_arm:
    mass: 120.0
    orientation: main_arm
    origin: {point: [l0, d0]}
    com: [0.45*l1, 0.0, 0.0]
    inertia: [2.0, 18.0, 18.0]
  forearm:                     # pivots at the elbow; includes the rear extension r_c
    mass: 100.0
    orientation: forearm
    origin: {point: [l0, d0], main_arm: l1}
    com: [0.35, 0.0, 0.0]
    inertia: [1.5, 20.0, 20.0]
  drive_crank:                 # on the shoulder axis, points away from the forearm
    mass: 40.0
    orientation: forearm
    origin: {point: [l0, d0]}
    com: [-0.5*r_c, 0.0, 0.0]
    inertia: [0.3, 1.5, 1.5]
  drive_link:                  # crank end -> forearm rear end, parallel to the main arm
    mass: 25.0
    orientation: main_arm
    origin: {point: [l0, d0], forearm: -r_c}
    com: [0.5*l1, 0.0, 0.0]
    inertia: [0.1, 3.5, 3.5]
  lower_levelling_rod:         # turret pivot -> levelling plate, parallel to the main arm
    mass: 12.0
    orientation: main_arm
    origin: {point: [l0 - 0.25, d0 + 0.05]}
    com: [0.5*l1, 0.0, 0.0]
    inertia: [0.05, 1.6, 1.6]
  levelling_plate:             # triangle plate on the elbow axis, translates
    mass: 20.0
    orientation: level
    origin: {point: [l0, d0], main_arm: l1}
    com: [-0.15, 0.0, 0.0]
    inertia: [0.4, 0.4, 0.6]
  upper_levelling_rod:         # levelling plate -> wrist housing, parallel to the forearm
    mass: 12.0
    orientation: forearm
    # Plate pivot, assumed elbow + (-0.20, -0.05): with the elbow and the lower-rod pivot
    # elbow + (-0.25, +0.05) it puts the plate's centroid at its COM, elbow + (-0.15, 0).
    origin: {point: [l0 - 0.20, d0 - 0.05], main_arm: l1}
    com: [0.5*l2, 0.0, 0.0]
    inertia: [0.05, 1.8, 1.8]
  wrist_housing:               # on the wrist axis, kept level by the levelling linkage
    mass: 60.0
    orientation: level
    origin: {point: [l0, d0], main_arm: l1, forearm: l2}
    com: [0.10, 0.0, -0.10]
    inertia: [1.0, 1.2, 0.9]
  flange_gripper:
    mass: 80.0
    orientation: tool
    origin: {point: [l0 + l3, d0 - d3 - d4], main_arm: l1, forearm: l2}
    com: [0.0, 0.0, 0.0]
    inertia: [4.5, 4.5, 8.0]   # only the yaw inertia (8) is from the issue; Ixx = Iyy assumed
  end_effector:                # the paper's lumped end effector: a point mass at the TCP
    mass: 80.0
    orientation: level
    origin: {point: [l0 + l3, d0 - d3 - d4], main_arm: l1, forearm: l2}
    com: [0.0, 0.0, 0.0]
    inertia: [0.0, 0.0, 0.0]

# Drive train, per joint. ASSUMED reference values. The node's torques include it (its
# parameter include_drive), as do motor sizing and `drive=True` in max payload / fastest move /
# torque; inverse_dynamics itself stays the paper's rigid body. Joint angle = motor angle /
# gear_ratio.
drive:
  gear_ratio: [220.0, 250.0, 250.0, 100.0]
  rotor_inertia: [0.006, 0.006, 0.006, 0.002]   # rotor + brake + gearbox input, motor side, kg*m^2
  viscous: [50.0, 80.0, 80.0, 10.0]             # joint side, N*m*s/rad
  coulomb: [100.0, 150.0, 150.0, 20.0]          # joint side, N*m
  # Coulomb friction uses the smooth sign tanh(qd / friction_band): within +-band (rad/s) it
  # ramps through zero, so torques stay continuous when a joint reverses.
  friction_band: 0.01
  motor_peak_torque: [40.0, 60.0, 60.0, 16.0]   # N*m, motor side
  motor_rated_torque: [20.0, 30.0, 30.0, 8.0]   # N*m, continuous (compared with RMS)
  motor_max_speed: [5000*rpm, 5500*rpm, 5500*rpm, 5000*rpm]   # rad/s
