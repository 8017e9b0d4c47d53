"""Business logic between the thin routes/workers and core + the store."""
