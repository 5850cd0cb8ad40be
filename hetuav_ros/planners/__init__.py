"""Planners: online (decide at each decision point from a UAV's view) or offline (plan per-UAV
task sequences that the one simulator executes). ``get_planner(name)`` builds one by name."""

from .base import OfflinePlanner, OnlinePlanner, Plan, PlanFollower, get_planner, planner_names, register, run_episode

__all__ = ["OfflinePlanner", "OnlinePlanner", "Plan", "PlanFollower", "get_planner", "planner_names",
           "register", "run_episode"]
