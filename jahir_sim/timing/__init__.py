"""When to deliver: the paper's Kalman timer, its fit from data, and delivery policies (numpy only)."""
