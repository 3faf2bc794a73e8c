"""The executor service: a PyBullet world that executes joint trajectories and drives the gripper
hardware (vacuum or fingers). :class:`services.executor.world.SimWorld` is the simulation core."""
