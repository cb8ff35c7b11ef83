%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 550.1405946444228, 0.0, 320.7363029808158, 0.0, 550.2883870166975, 238.63178130410864, 0.0, 0.0, 1.0 ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.10243984458599519, 0.0, 0.0, 0.0, 0.0 ]
avg_reprojection_error: 0.01994732290686801
