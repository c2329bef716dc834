# Property predictions for one trial, published by transfer_node.
# header.stamp is the trial's END stamp (sensor time), not the time of prediction.
std_msgs/Header header
string robot
string behavior
string[] contexts       # contexts used, "<behavior>-<modality>"
uint32 trial
string object_label     # the label the trial carried, if any (ground truth for evaluation)
PropertyEstimate[] properties
bool low_confidence     # any property below the confidence threshold
