# One static, non-agent entity: a food location or an obstacle.
# Frame: arena (REP 103). Units: metres.

uint8 KIND_FOOD=0
uint8 KIND_OBSTACLE=1

uint32 id                    # index within its kind, 0-based
uint8 kind                   # one of KIND_*
geometry_msgs/Point position # centre, m (z = 0)
float32 radius               # m
