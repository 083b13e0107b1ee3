printer: sla_resin
scale: 0.3
base: flat
scan_units: cm
notes: scan exported in centimetres by the booth scanner
