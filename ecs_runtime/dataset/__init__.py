"""Self-supervised labels and the training data set (paper Sec. 3.3). Offline: not used by the robot-PC processes,
except the cloud preprocessing that the runtime shares with the data set."""
