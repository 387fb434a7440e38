# The payload mass the measured joint state supports (advisory monitoring, not a safety
# function). Stamped with the measurement's time.
std_msgs/Header header
# kg: in motion the least-squares fit over a sliding window; at rest the middle of the bound
# static friction leaves (NaN without data)
float64 mass
# kg: standard error of the fit in motion; NaN at rest (a bound, not a fit)
float64 std_error
# kg: the payload_mass the cell announced
float64 assumed_mass
# the announced mass agrees with the measurements (within monitor_payload_tolerance)
bool consistent
