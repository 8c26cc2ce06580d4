"""`python -m afc_mujoco` is the `afc-mujoco` command."""

from afc_mujoco.cli import main

main()
