"""Camera ingest: OpenCV VideoCapture (device, file, URL) or the sim camera topic ->
stamped, rectified mono8 CameraFrame + CameraInfo (DESIGN.md §1, §4)."""
