"""`python -m afc_mujoco` is the `afc-mujoco` command."""

from afc_mujoco.cli.entry import main

main()
