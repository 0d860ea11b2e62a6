"""The shoot's biology (docs/model.md §4–§7): growth kinematics, lignification, the stimuli
(gravitropism, proprioception, phototropism, the oscillator), statoliths, memories and delay
histories, and the differential growth that turns them into rest curvature."""
