"""CoachLab web backend (FastAPI)."""
