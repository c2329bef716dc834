# A robot starts, ends or aborts one behavior on one object.
# header.stamp is the robot's time of the event (same clock as the sensor headers).
uint8 START=0
uint8 END=1
uint8 ABORT=2

std_msgs/Header header
string robot            # robot profile name, e.g. "ur5"
string behavior         # grasp, pick, hold, shake, lower, drop or push
string object_label     # object name ("color-content-weight"); empty on an unlabeled run
uint32 trial            # trial index of this behavior on this object
uint8 phase             # START, END or ABORT
string object_id        # object-instance key of this exploration session, set by the robot's
                        # own code (not the ground-truth label); empty: not known
