# One sample of the resource-pressure monitor (one per /rams/pressure message).

std_msgs/Header header

uint64 seq

# The pressure index R(t) in [0, 1].
float64 r

# Its signals, each in [0, 1]: CPU and memory pressure.
float64 cpu
float64 mem

# SoC temperature in degrees Celsius; NaN when not measured.
float64 temperature_c

# Battery pressure in [0, 1]; NaN when there is no battery.
float64 battery

# Where the CPU share came from (psi, proc, external, ...).
string cpu_source
