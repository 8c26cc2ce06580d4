"""afc-mujoco: the Mailah-Hewit-Meeran Active Force Control experiment, rebuilt on MuJoCo."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("afc-mujoco")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+source"
