"""The fault model: link faults and delivery, measurement noise, process faults, and the
counter-based random numbers they draw; one implementation for the engine and the swarm."""
