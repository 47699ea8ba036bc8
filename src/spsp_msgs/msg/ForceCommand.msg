# The force a policy commands a robot to apply during one control tick.
#
# Frame: header.frame_id "arena" (REP 103, world-fixed, not the robot body). Units: newtons on a
# robot of unit mass (so numerically an acceleration, m/s^2).

int16 ACTION_NONE=-1

std_msgs/Header header          # stamp: when the command was computed
uint32 id                       # robot index the command is for
uint64 tick                     # control tick the command answers (RobotStateArray.tick)
geometry_msgs/Vector3 force     # N, arena frame (z = 0)
int16 action                    # index of the discrete action behind the force, or ACTION_NONE
