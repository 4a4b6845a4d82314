"""Background jobs of the service (identifications, validations) on one bounded job runner."""
