"""cart_move: IK, joint-space and straight-line Cartesian planning, ruckig timing, execution."""
