"""`python -m afc_mujoco` is the `afc-mujoco` command."""

from afc_mujoco.cli.app import main

main()
