"""Request and response models of the curator's API, kept apart from the ORM models."""
