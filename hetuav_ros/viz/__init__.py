"""Pictures of schedules (matplotlib, Agg backend, no display needed)."""

from .gantt import plot_gantt

__all__ = ["plot_gantt"]
