printer: sandstone_color
height_mm: 120
base: plinth
reference: SO-1002
