"""The gas phase of CFD-DEM (issue 13): the uniform fluid grid, the particle-grid transfer
(deposition and interpolation) and its diffusion filter, the pressure Poisson solve. The rest
of the gas solver and the fluid force term come next."""
