"""PyBullet simulation of the dual-arm robot, RGB-D camera, objects, tasks and the ground-truth judge."""
