# All static entities of the current episode. Published transient-local: late joiners get it.

std_msgs/Header header       # stamp: when the episode's layout was set; frame_id: "arena"
uint32 episode               # episode the layout belongs to, counts from 1
StaticEntity[] entities      # food locations and obstacles of this episode
