# driftfuse_msgs/msg/GyroPulses: ring-laser-gyro pulse increments (topic /rlg/gyro).
# The message log_time t (ns) ends the interval (t - interval_ns, t].
# rate [deg/h] = pulses * pulse_equivalent_arcsec / (interval_ns * 1e-9); the pulse equivalent is
# in the MCAP metadata record "driftfuse.sim".
int64 pulses        # signed pulse count over the interval
uint64 interval_ns  # interval length, ns
