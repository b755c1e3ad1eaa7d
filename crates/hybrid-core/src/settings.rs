//! The range checks of every settings struct's `validate()` in the
//! workspace: one [`InvalidSetting`] naming the setting, its value and what
//! is allowed, which each crate's error enum wraps.

/// A setting (or parameter) outside its allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{name}` = {value}: {reason}")]
pub struct InvalidSetting {
    /// The setting's name (a path such as `penalties.path` for a nested one).
    pub name: &'static str,
    /// Its value (a count as a float).
    pub value: f64,
    /// What is allowed.
    pub reason: &'static str,
}

/// `Ok` when `ok` holds, otherwise the setting `name` = `value` is refused for `reason`.
pub fn require(name: &'static str, value: f64, ok: bool, reason: &'static str) -> Result<(), InvalidSetting> {
    if ok { Ok(()) } else { Err(InvalidSetting { name, value, reason }) }
}

/// A finite number > 0.
pub fn positive(name: &'static str, value: f64) -> Result<(), InvalidSetting> {
    require(name, value, value.is_finite() && value > 0.0, "must be a positive number")
}

/// A finite number >= 0.
pub fn non_negative(name: &'static str, value: f64) -> Result<(), InvalidSetting> {
    require(name, value, value.is_finite() && value >= 0.0, "must be a non-negative number")
}

/// A count >= 1.
pub fn at_least_one(name: &'static str, count: usize) -> Result<(), InvalidSetting> {
    require(name, count as f64, count >= 1, "must be >= 1")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_check_refuses_what_it_names_and_accepts_the_rest() {
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(positive("tol", bad).unwrap_err().name, "tol");
        }
        assert!(positive("tol", 1e-300).is_ok());
        assert!(non_negative("mu", 0.0).is_ok());
        for bad in [-1e-300, f64::NAN, f64::NEG_INFINITY] {
            assert_eq!(non_negative("mu", bad).unwrap_err().reason, "must be a non-negative number");
        }
        assert_eq!(at_least_one("max_iterations", 0).unwrap_err().value, 0.0);
        assert!(at_least_one("max_iterations", 1).is_ok());
        let e = require("armijo", 0.7, false, "must be in (0, 0.5)").unwrap_err();
        assert_eq!(e.to_string(), "`armijo` = 0.7: must be in (0, 0.5)");
    }
}
