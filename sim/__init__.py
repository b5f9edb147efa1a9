"""The pymunk world, maps, doors, noisy sensors and the lockstep clock."""
