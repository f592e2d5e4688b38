# flow-1 (Table III): the default scenario at p = 0.3.
name: flow1
arrival_probability: 0.3
ego_start_distance: 186.4
