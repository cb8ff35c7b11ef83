%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 549.8142836897218, 0.0, 321.2812739655041, 0.0, 550.0189116864968, 238.46144204885925, 0.0, 0.0, 1.0 ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.10579750615523581, 0.04851019727622112, 8.405657937155468e-06, 0.00023315099716896055, 0.0 ]
avg_reprojection_error: 0.019818594627149643
