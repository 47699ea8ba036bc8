# Every robot's state at one instant, published in one message so that a tick is atomic.
# Frame and units as in RobotState.

std_msgs/Header header       # stamp: when the states were measured; frame_id: "arena"
uint64 tick                  # control tick, from 1 in both modes (0: the bridge starting up)
RobotState[] states          # one entry per robot, including dead ones (alive = false)
uint32 episode               # episode the states belong to (StaticEntities.episode), from 1
bool terminal                # true on an episode's outcome: the states after its last step,
                             # published before the reset; no command answers them
