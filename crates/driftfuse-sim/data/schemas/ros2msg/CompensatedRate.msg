# driftfuse_msgs/msg/CompensatedRate: bias-compensated gyro rate written by `driftfuse apply`.
float64 rate_dph    # measured rate minus predicted bias, deg/h
float64 bias_dph    # predicted bias that was subtracted, deg/h
uint64 interval_ns  # averaging interval, ns
