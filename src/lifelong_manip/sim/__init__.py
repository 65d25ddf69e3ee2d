"""PyBullet simulation: dual-arm robot, RGB-D camera, objects, tasks, ground-truth judge."""
