# The paper's regime made honest (SUMO-NOTES.md, second study): FNI-RL geometry, priority junction,
# oncoming cars that do not yield to the ego, physical collision checks at 0.1 s.
name: default
arrival_probability: 0.5
ego_start_distance: 186.4
