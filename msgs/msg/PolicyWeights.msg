# One chunk of a policy version that a fleet learner publishes to its edges (reliable,
# transient local: an edge that joins late gets the current version at once). The chunks of a
# version, joined in order, are a safetensors file: the actor, the critic ensemble, log α, γ_H
# and its velocity, and the input statistics when the policy normalizes (egtqc_node's
# `fleet::weights`).

# The task the policy was trained on (`dmc:walker-walk`): an edge refuses another task's.
string task
# The learner process that made it (a new id each start): an edge serves the newest complete
# version of the learner it last heard, and the first complete one of a learner that started
# anew (whose count starts again).
string learner
# The learner's publication count.
uint64 version
# Rollbacks the learner had applied when it made this version.
uint64 epoch
# FNV-1a 64 of the whole payload: a version whose joined chunks differ is refused.
uint64 checksum
# This chunk's place (0-based) and how many the version has.
uint32 chunk
uint32 chunks
uint8[] data
