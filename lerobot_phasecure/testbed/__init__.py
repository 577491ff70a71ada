"""The LIBERO testbed: task configs, a state-only simulation wrapper, the scripted expert,
pluggable defects, demonstration generation, an online phase tracker and a closed-loop
evaluator.

Nothing here is imported by the curation engine; importing `lerobot_phasecure.testbed.env`
imports LIBERO lazily, only when an environment is built.
"""
