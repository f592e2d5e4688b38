# Beyond the paper: a left turn that needs waiting for a gap. The ego starts 30 m before the stop line
# (it arrives before it could time a gap by its approach speed) and oncoming cars stay on the lane they
# entered (lcKeepRight 0), so all three oncoming lanes carry traffic.
name: yield
arrival_probability: 0.5
ego_start_distance: 30.0
background_types:
  - keep_right: 0.0
