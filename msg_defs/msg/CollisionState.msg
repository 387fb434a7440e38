# The dynamics node's collision check on the measured joint state (advisory monitoring, not a
# safety function). Stamped with the measurement's time; joint values in the node's joint order.
std_msgs/Header header
# true while a residual is outside its band (and no lost payload explains it)
bool collision
# the joints over their threshold
string[] joints
# estimated external joint torque (N*m): the momentum observer's residual
float64[] residual
# the bands (N*m): constant + factor * |commanded torque|
float64[] threshold
