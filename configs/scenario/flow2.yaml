# Table III flow-2: the default scenario at p = 0.7.
name: flow2
arrival_probability: 0.7
ego_start_distance: 186.4
