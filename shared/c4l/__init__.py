"""VLM-C4L core: settings, data model, blob store, task contracts and the ML core shared by every service."""

__version__ = "0.1.0"
