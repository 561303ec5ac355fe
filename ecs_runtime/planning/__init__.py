"""Pure planning math for ecs-runtime: goal files, the Eq. 3 cost, MPPI, swept-area IoU."""
