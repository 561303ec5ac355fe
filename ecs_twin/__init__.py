"""The MuJoCo digital twin of the cell and its processes (the `[sim]` extra). The robot-PC package never imports it;
it speaks the hardware's messages and protocols instead."""
try:
    import mujoco  # noqa: F401
except ImportError as exc:  # pragma: no cover - exercised only on a base install
    raise ImportError("ecs_twin needs MuJoCo: pip install 'ecs[sim]'") from exc
