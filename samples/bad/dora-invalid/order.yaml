printer: sandstone_color
height_mm: 100
scan_units: cm
