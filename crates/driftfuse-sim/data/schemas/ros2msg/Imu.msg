# sensor_msgs/msg/Imu. Used for /rlg/imu (`driftfuse sim --gyro imu`): the gyro as a rate.
# header.stamp = log_time t (ns), the end of the counting interval (t - interval_ns, t], where
# interval_ns is the `gyro_interval_ns` entry of the MCAP metadata record "driftfuse.sim".
# angular_velocity.z [rad/s] = pulses * pulse_equivalent_rad / (interval_ns * 1e-9): the pulse
# count of the interval as a rate, so it carries the pulse quantization and gives exactly the
# same bin rates as the /rlg/gyro pulse form. x and y are 0 (single-axis gyro).
# orientation is not estimated (identity, orientation_covariance[0] = -1); there is no
# accelerometer (linear_acceleration 0, linear_acceleration_covariance[0] = -1); the
# angular_velocity_covariance is all 0 (unknown).
std_msgs/Header header
geometry_msgs/Quaternion orientation
float64[9] orientation_covariance
geometry_msgs/Vector3 angular_velocity
float64[9] angular_velocity_covariance
geometry_msgs/Vector3 linear_acceleration
float64[9] linear_acceleration_covariance
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
