//! Tests of the sim layer that need a whole world (unit tests live beside the code).
