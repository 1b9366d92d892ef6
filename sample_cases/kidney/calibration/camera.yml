%YAML:1.0
---
image_width: 1280
image_height: 720
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.1401472431495336e+02, 0., 6.4270000000000005e+02, 0.,
       9.1401472431495336e+02, 3.5739999999999998e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -1.2000000000000000e-01, 5.0000000000000003e-02,
       5.0000000000000001e-04, -2.9999999999999997e-04, 0. ]
