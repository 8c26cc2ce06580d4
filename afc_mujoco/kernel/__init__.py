"""The compiled closed loop: laws written once as numpy code, compiled by numba into one step loop.

`law` marks a function that both paths run: the numpy path calls it as it is; the compiled loop
(`loop.py`) inlines it as machine code. `mujoco_c` gives the loop MuJoCo's C functions.
`engine()` says which path a batch takes (AFC_MUJOCO_ENGINE: auto, compiled or numpy).
"""
