# The feature vector of one modality of one trial.
string name             # audio, effort or force
uint32[] shape          # e.g. [10, 10]: temporal bins x channels (time-major)
float32[] data          # row-major values, prod(shape) of them
string method           # how it was computed, e.g. "logmel-histogram" or "temporal-bin-mean"
