"""Exception types of the workcell's core library."""


class PamPogoError(Exception):
    """Base class of every error raised by pam_pogo_core."""


class ConfigError(PamPogoError):
    """A configuration file or value is missing or invalid."""


class KinematicsError(PamPogoError):
    """Cylinder lengths that cannot be turned into a pose (non-finite, out of reach)."""


class TeachError(PamPogoError):
    """A teach recording that cannot give a mean trajectory (too short, too irregular)."""


class BagError(PamPogoError):
    """A bag that cannot be written, read or recovered."""


class AnalysisError(PamPogoError):
    """A bag that lacks what an analysis needs."""


class PlannerError(PamPogoError):
    """A motion-planning problem that cannot be set up or solved."""
