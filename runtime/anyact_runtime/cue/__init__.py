"""The sparse local 2D cue: the Cue type and its one normalisation, the keypoints files a user clicks,
and the learned heads' keypoint sets mapped to the cue joints."""
