//! Simulated world: flow field, filament plume, vehicle, instruments.
