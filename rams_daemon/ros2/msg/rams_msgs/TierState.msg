# The tier RAMS ran one frame on (one per /rams/inference message).

std_msgs/Header header

# The frame's sequence number in its run.
uint64 seq

# NANO, SMALL or MEDIUM.
string tier

# The switching policy that chose it.
string policy

# The resource-pressure index R the tier was chosen with, in [0, 1]; NaN when the monitor stalled.
float64 r

# True when the pressure monitor had stalled and the fail-safe tier (MEDIUM) ran.
bool stalled

# True when the frame held a vulnerable road user (person, cyclist).
bool vru

# True when this frame was a scheduled accuracy probe on the probe tier.
bool probe

# Preprocessing + inference + postprocessing, milliseconds.
float64 latency_ms
