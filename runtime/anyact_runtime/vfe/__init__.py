"""The video feature extractor: video input, the tracker of clicked keypoints (path A), the learned
keypoint heads and BlazePose (path B), and the router that picks a path."""
