"""CoachLab core: simulation, control and learning; never imports server."""
