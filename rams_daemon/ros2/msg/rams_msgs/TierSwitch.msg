# A change of tier (one per /rams/tier_switch message).

std_msgs/Header header

# The tier before; empty for the first tier of a run.
string from_tier

# The tier after: NANO, SMALL or MEDIUM.
string to_tier

# R at the switch, in [0, 1]; NaN when unknown (a stall).
float64 r

# Why: start, pressure, vru-lock, stall, stall-recovered, probe, deadline, deadline-retry.
string reason
