"""Contact-feature models behind one interface (ContactModel): the exported ONNX network and the rigid baseline.
No torch here: the robot PC runs the model through onnxruntime."""
