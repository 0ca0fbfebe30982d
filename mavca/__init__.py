"""mavca: monocular reactive collision avoidance for MAV teleoperation (Brilli et al., ICRA 2023).

Importing the package registers the gymnasium env ``mavca/Teleop-v0``.
"""

from gymnasium.envs.registration import register, registry

from mavca.worlds import ALL_SCENARIOS, SCENARIOS

__all__ = ["SCENARIOS", "ALL_SCENARIOS"]
__version__ = "0.1.0"

if "mavca/Teleop-v0" not in registry:
    register(id="mavca/Teleop-v0", entry_point="mavca.envs:TeleopEnv")
