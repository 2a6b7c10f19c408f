"""State estimation: a generic extended Kalman filter and the leader-velocity EKF of the benchmark."""
