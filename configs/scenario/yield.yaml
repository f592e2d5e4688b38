# Beyond the paper: the ego starts 60 m before the stop line, so it reaches the conflict area
# before it can time a gap by speed alone and must wait for one.
name: yield
arrival_probability: 0.5
ego_start_distance: 60.0
