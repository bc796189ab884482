"""Raw foot-mounted IMU recordings to FootSLAM steps: :mod:`.imu_io` (the recording reader),
:mod:`.params` (the pipeline's settings), :mod:`.ins` (the ZUPT-aided INS) and :mod:`.zupt`
(zero-velocity detection, stride segmentation and the whole pipeline)."""
