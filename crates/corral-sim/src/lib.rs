//! Simulated robots and tasks on rapier3d.
