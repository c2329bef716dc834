# The recognised class of one property with the full class distribution.
string property         # weight, content or object
string label
float32 probability
string[] classes
float32[] probabilities
bool low_confidence     # probability below the transfer node's confidence threshold
