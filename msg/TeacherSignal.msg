# Signals that drive the origami reservoir at one simulation step: the teacher z(t) that is fed
# back during training, and the external input of the input creases.

# Phase of the run at this step.
uint8 WASHOUT=0      # reservoir driven (teacher forced), states discarded
uint8 TRAINING=1     # teacher forced, states collected to fit the readout
uint8 TEST=2         # teacher forced, readout fitted, scored open loop
uint8 CLOSED_LOOP=3  # readout output fed back instead of the teacher
uint8 DONE=4         # run finished, no more signals follow

# header.stamp: simulation time of the step.
std_msgs/Header header

# Simulator step index (same counter as ReadoutOutput.step).
uint64 step

# Target z(t) fed back into the feedback creases during teacher forcing, one value per output
# (dimensionless); empty in phases without a teacher (CLOSED_LOOP, DONE) and in tasks without
# feedback.
float64[] teacher

# External input of the input creases: u(t) for the emulation tasks, epsilon(t) for the
# modulation task (dimensionless; the creases turn it into a rest-angle change in rad).
# Empty when the task has no input creases.
float64[] input

# Target of the readout output of sample `step` (what the task scores it against), in every
# phase where the task has one; never fed back. Lets a recorded run be plotted from the bag.
float64[] reference

# One of the phase constants above.
uint8 phase
