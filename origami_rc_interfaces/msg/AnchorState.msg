# State of the anchors of the earthworm-like crawler: which body segments grip the ground.
# The three arrays are parallel: entry i describes segment[i].

# header.stamp: simulation time of the state.
std_msgs/Header header

# Segment names, from head to tail (for example "segment_0", "segment_1", ...).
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
