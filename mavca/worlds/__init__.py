"""Worlds: primitives, materials, the object catalog, scene generators and the scenario catalog."""

from mavca.worlds.primitives import Primitive, World
from mavca.worlds.scenarios import ALL_SCENARIOS, SCENARIOS, check_world_scenario, make_world

__all__ = ["Primitive", "World", "SCENARIOS", "ALL_SCENARIOS", "check_world_scenario", "make_world"]
