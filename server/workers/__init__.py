"""Workers: render, coach and sysid loops over the job table (call services, never routes)."""
