//! The choices a user names (agents, presets, physics, backends, orders, SIMD levels): each is
//! an enum deriving clap's `ValueEnum`, whose derived name is the one the command line, the
//! logs and `config.json` use (serde's `rename_all = "lowercase"`, or `"kebab-case"` where a
//! name has two words, writes the same: a test holds it). No name is written out by hand.

use std::collections::BTreeSet;
use std::sync::Mutex;

use clap::ValueEnum;

/// An enum of named choices.
pub trait Named: ValueEnum + 'static {
    /// The name the command line gives the value.
    fn name(&self) -> &'static str {
        let value = self
            .to_possible_value()
            .expect("every choice has a name (no variant is skipped)");
        intern(value.get_name())
    }

    /// The value of `name`, or an error that lists the names.
    fn parse(name: &str) -> Result<Self, String> {
        Self::from_str(name, false).map_err(|_| format!("{name:?} is none of {}", Self::names()))
    }

    /// Every name, as a sentence lists them: "a, b and c".
    fn names() -> String {
        let names: Vec<&str> = Self::value_variants().iter().map(|v| v.name()).collect();
        match names.split_last() {
            Some((last, rest)) if !rest.is_empty() => format!("{} and {last}", rest.join(", ")),
            _ => names.concat(),
        }
    }
}

/// `name` as a `&'static str`: each distinct name is allocated once, and the choices have a
/// few dozen names in all.
fn intern(name: &str) -> &'static str {
    static NAMES: Mutex<BTreeSet<&'static str>> = Mutex::new(BTreeSet::new());
    let mut names = NAMES.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(&known) = names.get(name) {
        return known;
    }
    let leaked: &'static str = Box::leak(name.to_owned().into_boxed_str());
    names.insert(leaked);
    leaked
}
