"""The controller process: pacing, the read -> update -> write loop, run records, safe stop."""
