"""Message lookup, the Node base, the offline host and the rclpy glue."""
