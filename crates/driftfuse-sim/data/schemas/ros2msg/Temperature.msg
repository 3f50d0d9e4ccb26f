# sensor_msgs/msg/Temperature. Used for /rlg/temperature/* and /truth/optical_path_celsius.
std_msgs/Header header # stamp = log_time; frame_id = cavity_a | cavity_b | housing | optical_path
float64 temperature    # degC
float64 variance       # degC^2, 0 = unknown / ground truth
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
