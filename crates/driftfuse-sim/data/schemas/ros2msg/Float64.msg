# std_msgs/msg/Float64. Used for /rlg/photodiode (V), /rlg/dither (Hz), /truth/drift_dph (deg/h).
float64 data
