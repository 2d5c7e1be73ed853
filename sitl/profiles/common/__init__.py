"""What several profiles share (not a profile: it has no NAME): binding their sockets (sockets),
the ground-station link beside an autopilot (observer), what autopilots derive from the vehicle's
numbers (autopilot_vehicle) and the acceptance flight of their flight checks (acceptance)."""
