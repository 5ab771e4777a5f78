# Anchors of the earthworm-like crawler: which body segments grip the ground.  The gait node
# publishes it as the anchor command for a step (gait/anchor_commands), which the simulator or
# the robot's anchor driver applies.  The arrays are parallel: entry i describes segment[i].

# header.stamp: simulation time of the step the command drives (k dt for step k).
std_msgs/Header header

# Segment names: the crawler's anchored bottom rows, L_row0 .. L_row8 (left strip, tail to
# head) then R_row0 .. R_row8 (right strip).
string[] segment

# True when the segment's anchor is engaged (the segment does not slide), false when free.
bool[] anchored

# Fold angle of the creases that actuate the segment's anchor [rad] (the mean over the
# creases next to the anchored row), in the fold-angle convention of docs/MODEL.md (flat =
# pi; valley in (0, pi), mountain in (pi, 2 pi)); NaN before the first sample.
float64[] crease_angle

# Grip strength of each segment's anchor relative to the nominal grip (1; the gait node's
# turning input sets the left and right sides apart, in [0, 2]).  Empty: all 1.
float64[] grip_strength
