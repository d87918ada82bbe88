//! Loader tests: sanitizing, fixed-joint merges, mesh paths, the robot files from the field.
