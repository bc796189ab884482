"""FeetSLAM: open collaborative indoor mapping built on FootSLAM."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("feetslam")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
