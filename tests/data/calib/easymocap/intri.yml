%YAML:1.0
---
names:
   - "01"
   - "02"
K_01: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1400., 0., 955.5, 0., 1402., 541.25, 0., 0., 1. ]
dist_01: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.12, 0.050000000000000003, 0.001, -0.00050000000000000001,
       0. ]
K_02: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1650., 0., 540., 0., 1650., 962., 0., 0., 1. ]
dist_02: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0.080000000000000002, -0.02, 0., 0., 0.0030000000000000001 ]
