"""The project's error hierarchy. Lower-level errors are translated at module boundaries."""


class BoilerCtrlError(Exception):
    """Base of every error boiler_ctrl raises on purpose."""


class CatalogError(BoilerCtrlError):
    """The signal catalog is missing, malformed or inconsistent."""


class ConfigError(BoilerCtrlError):
    """A configuration file or parameter is missing, malformed or infeasible."""


class DataError(BoilerCtrlError):
    """Plant data (bag, CSV, frame) cannot be read or does not match the catalog."""


class ModelError(BoilerCtrlError):
    """A model file is missing, corrupt, tampered with or made for another catalog."""


class RecordingError(BoilerCtrlError):
    """A recording cannot be written or read."""
