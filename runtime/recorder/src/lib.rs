//! covey-recorder
