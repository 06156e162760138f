"""The world simulator: the paper's room and laboratory as a measurable digital twin (docs/simulator.md)."""

from magfuse.sim.scenario import Scenario, ScenarioError, load_scenario
from magfuse.sim.world import SurveyData, World

__all__ = ["Scenario", "ScenarioError", "SurveyData", "World", "load_scenario"]
