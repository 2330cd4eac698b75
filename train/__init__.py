"""Train stages, one module per algorithm (DESIGN.md): gan, ddpg (mgh and baselines), her, bc, ppo, a2c, a3c, adqn.

Every stage loads its data through :func:`mghdata.transitions.load_transitions`
or trains online on the gymnasium environments of :mod:`mghdata.envs`.
"""
