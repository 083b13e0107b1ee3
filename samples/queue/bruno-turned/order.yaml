printer: mjf_pa12
height_mm: 180
base: plinth
reference: SO-1002
