"""Joint closed-loop prediction of a traffic scene with any DriverPolicy (no rclpy)."""
