"""Planners: online (decide at each decision point from a UAV's view) or offline (plan per-UAV
task sequences that the one simulator executes). ``get_planner(name)`` builds one by name,
``planner_from_spec("online:ga:n_gen=10")`` from a planner spec (``spec.py``)."""

from .base import OfflinePlanner, OnlinePlanner, Plan, get_planner, planner_names, register
from .episode import run_episode
from .follow import PlanFollower
from .spec import PlannerSpec, format_spec, parse_spec, planner_from_spec

__all__ = ["OfflinePlanner", "OnlinePlanner", "Plan", "PlanFollower", "get_planner", "planner_names",
           "register", "run_episode", "PlannerSpec", "format_spec", "parse_spec", "planner_from_spec"]
