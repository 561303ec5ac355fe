"""Offline training of the contact-feature dynamics model (torch; the `[train]` extra). The robot PC never imports
this package: it loads the exported ONNX graphs through ecs_runtime.model."""
