"""The LIBERO testbed: where the demonstrations come from and where policies are tested.

- `config`: task configs (`lerobot_phasecure/configs/tasks/*.json`), validated before any simulation.
- `libero_setup`: imports LIBERO with its configuration in a private temporary folder.
- `env`: the state-only environment, 4-D action (xyz delta + gripper), named channels.
- `tracker`: the online phase tracker, reading only the policy's observation.
- `expert`: the four-phase scripted expert, driven by the tracker.
- `defects`: pluggable defects that edit the expert's commands (`early_release`, ...).
- `rollout`: one closed-loop episode, shared by generation and evaluation.
- `seeds`: disjoint demonstration and evaluation reset seeds.
- `generate`: `phasecure generate`, the contaminated LeRobotDatasets.
- `evaluate`: `phasecure eval`, closed-loop success with a Wilson interval.

Nothing here is imported by the curation engine; LIBERO is imported only when a config is
validated or an environment is built.
"""
