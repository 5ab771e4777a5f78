# Score of a reservoir computing task, published while the task runs and once at the end.

# header.stamp: simulation time at which the score was computed.
std_msgs/Header header

# Task name as on the command line: quadratic, van_der_pol, lissajous, emulation,
# emulation_input_sensors, modulation, stability, failure_recovery.
string task

# Mean squared error between readout output z* and target z over the scored samples, one value
# per output, in (target unit)^2 (dimensionless for the paper's tasks).
float64[] mse

# The task's single figure of merit: the Euclidean norm of mse over the outputs (paper: "a norm").
float64 mse_combined

# Number of samples (simulator steps) that entered mse.
uint64 steps_scored

# False for running scores, true for the final score of the run (no more scores follow).
bool final

# Stability and failure-recovery tasks (false / NaN for the others).
# stability: recovered = on the target cycle from some 10 s window within the first 100 s on
# and staying there; recovery_time_s = start of that window [s].
# failure_recovery: recovered = back on the cycle after the failure ended; recovery_time_s =
# seconds from the end of the failure to the first one-period window on the cycle.
bool recovered
float64 recovery_time_s

# False when the run was not the run that was asked for: in lockstep a step ran without its
# command, a command was refused (a duplicate, one for another step, a second publisher's) or
# came late, or no simulator status covered the scored span.  The score is then not a result
# of the design (invalid_reason says why); the task node exits 4.
bool valid
string invalid_reason
