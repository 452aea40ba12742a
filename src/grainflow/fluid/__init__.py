"""The gas phase of CFD-DEM (issue 13, docs/cfddem.md): the uniform fluid grid, face
conditions, the particle-grid transfer and its diffusion filter, the gas step with its
pressure Poisson solve, and the coupling to the particles (FluidCoupling)."""
