printer: polyjet_color
height_mm: 180
base: plinth
reference: SO-1002
