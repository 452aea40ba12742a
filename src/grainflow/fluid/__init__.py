"""The gas phase of CFD-DEM (issue 13): the uniform fluid grid and the particle-grid transfer
(deposition and interpolation). The gas solver and the fluid force term come next."""
