//! CPT planner.
