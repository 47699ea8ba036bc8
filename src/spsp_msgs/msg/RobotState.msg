# The state of one robot, as the simulator or the hardware bridge measured it.
#
# Frame: header.frame_id, normally "arena": REP 103, x east, y north, z up, origin at the arena
# centre. Units: metres, metres per second. The simulated arena is the square [-1, 1]^2 m; the
# bridge scales a real arena into this frame, so policies see the units they were trained in.

uint8 ROLE_SHEEP=0
uint8 ROLE_WOLF=1

std_msgs/Header header       # stamp: when the state was measured (sim time under use_sim_time)
uint32 id                    # robot index, unique within the swarm, 0-based
uint8 role                   # one of ROLE_*
bool alive                   # false once a sheep is caught or a robot left play; kept for inspection
uint64 tick                  # control tick the state belongs to in lockstep mode; counts from 1
geometry_msgs/Point position # centre of the disc, m (z = 0)
geometry_msgs/Vector3 velocity # m/s in the arena frame (z = 0)
float32 radius               # disc radius, m
