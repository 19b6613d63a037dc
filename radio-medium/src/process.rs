//! The radio-medium process loop.
