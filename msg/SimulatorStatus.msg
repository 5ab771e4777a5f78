# Health of the origami simulator node, published periodically and on every state change.

uint8 RUNNING=0   # stepping normally
uint8 WAITING=1   # paused: waiting for a command (or for the clock) before the next step
uint8 DIVERGED=2  # the integration diverged; the node stopped stepping (see message)
uint8 DONE=3      # the requested duration has been simulated

# header.stamp: simulation time of the last completed step.
std_msgs/Header header

# Number of completed simulator steps.
uint64 step

# Simulated time [s] (= step * dt).
float64 sim_time

# One of the state constants above.
uint8 state

# Steps at which no fresh actuation command had arrived and missing_command_policy applied
# (lockstep: only once no command source was alive, or the command was lost).
uint64 missed_commands

# Commands refused: malformed (length, NaN/Inf, an unsafe rest angle) or, in lockstep, out of
# sequence (a duplicate, a command for another step, a second publisher's: the DDS
# publication sequence number tells which step a command is for).
uint64 refused_commands

# Of the refused commands, those that arrived after their step had been taken with
# missing_command_policy.
uint64 late_commands

# What the simulator does when no command has arrived within command_timeout: "hold" (keep the
# last command) or "zero" (no actuation: rest angles back to phi0).
string missing_command_policy

# True while an injected sensor and actuator failure is active (parameters fault_start_s,
# fault_duration_s): commands are dropped (no actuation, rest angles phi0) and every sensor
# crease reads 0 (position and velocity), as in the paper's failure test.
bool fault_active

# Human-readable detail: the cause of a divergence (step, time and cause), else empty.
string message
