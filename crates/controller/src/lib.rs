//! The local-model controller and the PD servo baseline: filled by the evaluation issue; nothing here yet.
