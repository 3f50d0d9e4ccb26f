//! Writing MCAP files (used by the simulator and by `apply`).
