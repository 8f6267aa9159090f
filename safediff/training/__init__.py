"""Training: one objective per model kind (diffusion, value, inverse dynamics, forward dynamics)
and one loop that trains any of them (`trainer`), alone or as several torchrun processes
(`distributed`)."""
