"""The errors a run raises, below every layer that raises them (the simulation loop, the fluid
coupling), so that none of them imports a layer above it."""


class SimulationError(RuntimeError):
    """The run reached an unphysical state; the message names the particle, time and cause."""
