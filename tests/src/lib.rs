//! Integration tests of kanegen (see `tests/`).
