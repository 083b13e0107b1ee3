printer: sandstone_color
height_mm: 100
base: flat
reference: SO-1001
