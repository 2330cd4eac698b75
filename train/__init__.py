"""Train stages, one module per algorithm (DESIGN.md): gan, ddpg (mgh and baselines), her, bc, ppo, a2c, a3c, adqn.

Every stage loads its data through :func:`mghdata.lerobot.transitions.load_transitions` or trains online on the
gymnasium environments of :mod:`mghdata.quadroom`, :mod:`mghdata.coverage` and :mod:`mghdata.tactical`; its run
folder is :class:`train.run.Run`.
"""
