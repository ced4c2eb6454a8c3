"""Celery: one app factory, the task contracts, and the reconciler that keeps the broker in step with the DB."""
