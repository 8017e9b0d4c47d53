"""Tests for core.planner."""
