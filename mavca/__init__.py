"""mavca: monocular reactive collision avoidance for MAV teleoperation (Brilli et al., ICRA 2023).

Importing the package registers the gymnasium envs ``mavca/Teleop-v0`` and
``mavca/TeleopGrid-v0`` (its depth-grid twin, natively vectorised: `mavca.gridenv`).
``mavca.SCENARIOS`` lists the evaluation scenarios in Table I order; ``mavca.ALL_SCENARIOS``
adds "train" and "empty".
"""

from gymnasium.envs.registration import register, registry

__all__ = ["SCENARIOS", "ALL_SCENARIOS"]
__version__ = "0.1.0"

if "mavca/Teleop-v0" not in registry:
    register(id="mavca/Teleop-v0", entry_point="mavca.envs:TeleopEnv")
if "mavca/TeleopGrid-v0" not in registry:
    register(
        id="mavca/TeleopGrid-v0",
        entry_point="mavca.gridenv:TeleopGridEnv",
        vector_entry_point="mavca.gridenv:TeleopGridVecEnv",
    )


def __getattr__(name: str):
    # Scenario names live with the worlds; a lazy import keeps `import mavca.dynamics` light.
    if name in __all__:
        from mavca import worlds

        return getattr(worlds, name)
    raise AttributeError(f"module 'mavca' has no attribute {name!r}")
