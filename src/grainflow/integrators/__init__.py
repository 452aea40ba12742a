"""Time integration: the MFiX symplectic Euler scheme; the adaptive embedded scheme builds on it."""
