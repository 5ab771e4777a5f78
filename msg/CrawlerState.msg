# State of the earthworm-like crawler, published by the gait node.

# header.stamp: simulation time of the sample the state belongs to; frame_id: the odometry frame.
std_msgs/Header header

# Step index of that sample.
uint64 step

# Body centroid in the ground plane [m] (x across the body, y along it at the start).
float64 x
float64 y

# Heading of the body axis (tail to head) from +y, counter-clockwise positive [rad].
float64 heading

# Centroid velocity along the heading, averaged over the last gait period [m/s].
float64 forward_velocity

# Distance crawled along the start heading since the first sample [m].
float64 distance

# Gait phase atan2(z1, z2) of the readout output of this step, in (-pi, pi] [rad], and the
# number of gait cycles since the first output (unwrapped phase / 2 pi); NaN when the readout
# sent no output for the step (not yet trained).
float64 gait_phase
float64 cycles

# Anchor of each segment engaged (the gait node's current decision), in the order of
# AnchorState.segment.
bool[] anchored
