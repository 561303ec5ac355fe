"""The MuJoCo digital twin of the cell. Needs the [sim] extra; nothing outside this package imports it."""
try:
    import mujoco  # noqa: F401
except ImportError as exc:  # pragma: no cover - exercised only on a base install
    raise ImportError("ecs_runtime.sim needs MuJoCo: pip install 'ecs[sim]'") from exc
