"""Domain errors shared by the CLI and the services (mapped to HTTP in one place per app)."""


class EventKGError(Exception):
    """Base of every error this project raises on purpose."""


class ConfigError(EventKGError):
    """A setting is missing or wrong."""


class StoreUnavailable(EventKGError):
    """Neo4j cannot be reached."""


class MigrationError(EventKGError):
    """The schema cannot be migrated as asked (changed file, wrong dimension, index failed)."""


class NotFound(EventKGError):
    """An identifier names nothing in the graph."""


class BadInput(EventKGError):
    """Input data or a request is malformed."""
