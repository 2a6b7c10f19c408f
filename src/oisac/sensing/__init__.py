"""Camera sensing: intrinsics, camera_info files, and the screen geometry in the camera frame."""
