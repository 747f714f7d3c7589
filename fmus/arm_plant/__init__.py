"""arm_plant: the therapy robot's arm dynamics, eq. (2.3) (spec rehab.md section 2)."""
