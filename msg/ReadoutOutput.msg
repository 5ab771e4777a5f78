# Output z*(t) of the trained linear readout of the origami reservoir at one simulation step.
# Published once per readout sample (every simulator step unless the readout is decimated).

# header.stamp: simulation time of the sample (sim time, not wall clock).
# header.frame_id: unused (empty).
std_msgs/Header header

# Simulator step index the sample belongs to (0 = first step after the static equilibrium).
uint64 step

# z*(t) = W_out^T x(t): one value per readout output, in the units of the task's target
# (dimensionless for every task of the paper).
float64[] output

# Target z(t) of the same outputs when it is known (training, test and scored closed-loop
# phases); empty when no target exists.
float64[] reference

# Phase of a periodic target pattern at this sample [rad, in [0, 2 pi)], NaN if unknown or the
# task has no periodic pattern.
float64 phase

# True when z*(t) is fed back into the feedback creases (closed loop / generation), false during
# teacher forcing.
bool closed_loop

# Messages the readout has refused so far in this run: sensor samples it cannot use (names
# without the layout's creases, positions missing or not finite, undecodable) or that are not
# the next step's (a duplicate, one out of order, a second publisher's on joint_states), and
# teacher signals for a step already given.  Non-zero makes the task's score invalid.
uint64 refused_messages
