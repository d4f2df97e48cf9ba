%YAML:1.0
---
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1060., 0., 9.5950000000000000e+02, 0., 1060.,
       5.3950000000000000e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 2.0000000000000000e-02, -1.0000000000000000e-02, 0., 0., 0. ]
base_T_camera: !!opencmtrav-ix
   rows: 4
   cols: 4
   :dt d
   data: [ 0., -1., 0., 2.5000000000000000e-01, -1., 0., 0., 0., 0., 0.,
       -1., 1., 0., 0., 0., 1. ]
table_ÿÿÿÿÿz: 0.
image_width: 1920
image_height: 1080
