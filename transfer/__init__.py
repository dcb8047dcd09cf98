"""transfer: carry a human grasp from a base tool to a new tool of the same class (human side only)."""
