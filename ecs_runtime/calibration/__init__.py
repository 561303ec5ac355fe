"""Install-time calibration: F/T bias and tool mass, camera pose in the base frame. Pure solvers + file I/O here;
the procedures that drive the arm are in ecs_runtime.calibration.procedure (`ecs-calibrate`)."""
