//! iceoryx2's errors in words. Its `Display` is its `Debug`
//! (`NodeListFailure::InsufficientPermissions`), which tells a user little:
//! the innermost variant's name is split into words, with what to do for
//! the failures a user can act on.

use core::fmt::Debug;

/// `e` as a short lower-case phrase, e.g. `PublishSubscribeOpenError(
/// ServiceInCorruptedState)` → "service in corrupted state (a process
/// died while creating it: a rerun of the same run name cleans it)".
pub fn explain(e: &impl Debug) -> String {
    let text = format!("{e:?}");
    let variant = innermost(&text);
    let words = words(variant);
    match hint(variant) {
        Some(h) => format!("{words} ({h})"),
        None => words,
    }
}

/// The last identifier of a nested enum's Debug text.
fn innermost(text: &str) -> &str {
    let t = text.trim_end_matches(')');
    let start = t.rfind(['(', ':', ' ']).map_or(0, |i| i + 1);
    &t[start..]
}

/// "ExceedsMaxSupportedPublishers" → "exceeds max supported publishers".
fn words(camel: &str) -> String {
    let mut out = String::with_capacity(camel.len() + 8);
    for (i, c) in camel.chars().enumerate() {
        if c.is_uppercase() && i > 0 {
            out.push(' ');
        }
        out.extend(c.to_lowercase());
    }
    out
}

fn hint(variant: &str) -> Option<&'static str> {
    let h = if variant.contains("InsufficientPermissions") {
        "the run's files in /dev/shm or /tmp/iceoryx2 belong to another user: \
         run as that user, or remove them"
    } else if variant.contains("CorruptedState") || variant.contains("InconsistentState") {
        "a process died while creating it: a rerun of the same run name cleans it"
    } else if variant.contains("VersionMismatch") {
        "made by a process of another iceoryx2 version: stop it, or use another run name"
    } else if variant.contains("ExceedsMax") {
        "every slot is taken by other processes of this run"
    } else if variant.contains("BeingCreated") || variant.contains("InFlux") {
        "another process is creating or removing it at this moment"
    } else {
        return None;
    };
    Some(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    #[allow(dead_code)]
    enum Inner {
        ServiceInCorruptedState,
        ExceedsMaxSupportedPublishers,
        Unknown,
    }
    #[derive(Debug)]
    #[allow(dead_code)]
    enum Outer {
        OpenError(Inner),
    }

    #[test]
    fn the_innermost_variant_in_words_with_a_hint() {
        assert_eq!(
            explain(&Outer::OpenError(Inner::ServiceInCorruptedState)),
            "service in corrupted state (a process died while creating it: \
             a rerun of the same run name cleans it)"
        );
        assert_eq!(
            explain(&Inner::ExceedsMaxSupportedPublishers),
            "exceeds max supported publishers (every slot is taken by other processes of this run)"
        );
        assert_eq!(explain(&Inner::Unknown), "unknown");
        assert_eq!(
            innermost("NodeListFailure::InsufficientPermissions"),
            "InsufficientPermissions"
        );
        assert_eq!(explain(&Some(3)), "3");
    }
}
