"""The robot PC's perception: camera cloud -> model input (cloud), scanner cloud -> measured contact line (labeler).
The data set builds its inputs and labels with the same functions, so training and servoing see the same features."""
