"""The safety supervisor's parts, each in a module of its own (agents/supervisor.py wraps them)."""
