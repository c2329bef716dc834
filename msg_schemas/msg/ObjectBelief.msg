# The fused belief about one object under exploration, published by transfer_node after every
# trial it fuses (one message per trial per object). header.stamp: that trial's END stamp.
# Sessions are keyed by BehaviorEvent.object_id, else object_label, else one rolling session
# per robot ("<robot>#<n>"); see docs/nodes.md.
std_msgs/Header header
string robot
string object_key            # the object session's key
string object_label          # the label the trials carried, if any (ground truth for evaluation)
string[] behaviors           # behaviors fused so far, in the order done (a repeat listed again)
PropertyEstimate[] properties  # per property: the fused distribution (calibrated probability)
string next_behavior         # the suggested next behavior; empty when done
float32 expected_gain        # its expected gain in gain_unit; NaN when the plan has no estimate
string gain_unit             # what expected_gain measures (the plan's gain metric, e.g. "bits")
bool done                    # stop: every property settled, or nothing worth doing is left
