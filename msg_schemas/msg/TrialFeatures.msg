# Features of one completed trial, published by feature_extractor when the trial ends.
# header.stamp is the END stamp of the trial.
std_msgs/Header header
string robot
string behavior
string object_label     # empty when the run is unlabeled
uint32 trial
builtin_interfaces/Time start
builtin_interfaces/Time end
string feature_config_hash   # SHA-256 of the feature configuration that produced the data
ModalityFeatures[] modalities
string object_id             # the object-instance key the behavior events carried (empty: none)
