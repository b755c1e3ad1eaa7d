//! Periodic hybrid trajectory optimization (sparse SQP on faer + clarabel): filled by the trajectory-optimization issue; nothing here yet.
