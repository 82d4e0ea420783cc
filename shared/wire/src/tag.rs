//! The layout/version tag. It is a compile-time FNV-1a hash over this
//! crate's version; for every sample its name, size, alignment and the
//! name, type (checked against the struct at compile time) and offset of
//! every field; and every code the samples carry (control kinds, law codes,
//! status states). The creator of a service stores it as the
//! attribute [`TAG_KEY`]; every opener requires the same value, so a process
//! built from other sources refuses to connect instead of reading garbage.
//! (iceoryx2 already compares type name, size and alignment of the payload;
//! the tag also catches a reordered field or a changed meaning that keeps the
//! size.)

use core::mem::{align_of, offset_of, size_of};

use crate::samples::*;
use crate::status::{status_state, Status};

/// Attribute key under which every slosh service stores its tag.
pub const TAG_KEY: &str = "slosh.wire.tag";

/// Hidden test hook: a process started with this variable set uses its value
/// as its tag (to test that a mismatched process is refused).
#[doc(hidden)]
pub const TAG_OVERRIDE_ENV: &str = "SLOSH_WIRE_TAG_OVERRIDE";

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

const fn fnv_bytes(mut h: u64, b: &[u8]) -> u64 {
    let mut i = 0;
    while i < b.len() {
        h ^= b[i] as u64;
        h = h.wrapping_mul(FNV_PRIME);
        i += 1;
    }
    // Separator so that ("ab","c") and ("a","bc") differ.
    h ^= 0xff;
    h.wrapping_mul(FNV_PRIME)
}

const fn fnv_u64(h: u64, v: u64) -> u64 {
    fnv_bytes(h, &v.to_le_bytes())
}

macro_rules! layout {
    ($h:expr, $t:ty { $($f:ident: $ft:ty),* $(,)? }) => {{
        let mut h = fnv_bytes($h, stringify!($t).as_bytes());
        h = fnv_u64(h, size_of::<$t>() as u64);
        h = fnv_u64(h, align_of::<$t>() as u64);
        $(
            // The stated type must be the field's (checked at compile
            // time), so the tag changes when a field's type does.
            const _: fn(&$t) -> &$ft = |s| &s.$f;
            h = fnv_bytes(h, stringify!($f).as_bytes());
            h = fnv_bytes(h, stringify!($ft).as_bytes());
            h = fnv_u64(h, offset_of!($t, $f) as u64);
        )*
        h
    }};
}

/// The tag of the samples compiled into this binary.
pub const LAYOUT_TAG: u64 = {
    let mut h = fnv_bytes(FNV_OFFSET, env!("CARGO_PKG_VERSION").as_bytes());
    // The event mechanism: it fixes the layout of a listener's segment.
    h = fnv_bytes(h, b"event: futex doorbell (slosh_wire::doorbell::Bell)");
    h = layout!(
        h,
        Chain {
            m_pub: u64,
            e_recv: u64,
            e_pub: u64,
            c_recv: u64,
            c_pub: u64,
            a_recv: u64,
            a_pub: u64
        }
    );
    h = layout!(
        h,
        Measurement {
            seq: u64,
            t: f64,
            q: [f64; 4],
            u_applied: [f64; 2],
            deadline_ns: u64,
            chain: Chain
        }
    );
    h = layout!(
        h,
        Estimate {
            seq: u64,
            t: f64,
            q1: [f64; 4],
            q2: [f64; 4],
            q3: [f64; 4],
            chain: Chain
        }
    );
    h = layout!(
        h,
        Command {
            seq: u64,
            t: f64,
            controller_id: u32,
            law: u32,
            u: [f64; 2],
            u_law: [f64; 2],
            applied_seq: u64,
            chain: Chain
        }
    );
    h = layout!(
        h,
        Actuation {
            seq: u64,
            t: f64,
            u: [f64; 2],
            u_nominal: [f64; 2],
            h: f64,
            flags: u32,
            active_controller: u32,
            chain: Chain,
            basis: Basis
        }
    );
    h = layout!(
        h,
        Basis {
            estimate: u64,
            shadow: u32,
            n: u32,
            ids: [u32; BASIS_COMMANDS],
            seqs: [u64; BASIS_COMMANDS]
        }
    );
    h = layout!(
        h,
        Status {
            seq: u64,
            stamp_ns: u64,
            process: u32,
            pid: u32,
            state: u32,
            id: u32,
            cycles: u64,
            last_seq: u64,
            prev_id: u32,
            memory_locked: u32,
            du: f64,
            compute_p99_ns: u64
        }
    );
    h = layout!(
        h,
        Control {
            seq: u64,
            stamp_ns: u64,
            kind: u32,
            target: u32,
            arg: u64,
            arg_ns: u64,
            arg_f64: f64
        }
    );
    h = layout!(
        h,
        TrajectorySample {
            seq: u64,
            published_ns: u64,
            switch_cycle: u64,
            request: u64,
            trajectory: Trajectory
        }
    );
    h = layout!(
        h,
        ReplanMsg {
            seq: u64,
            stamp_ns: u64,
            request: u64,
            kind: u32,
            n_obstacles: u32,
            goal: [f64; 2],
            obstacles: [[f64; 5]; MAX_REPLAN_OBSTACLES],
            lead_s: f64,
            t_s: f64,
            t_end: f64,
            solve_ms: f64,
            switch_cycle: u64,
            reason: [u8; REPLAN_REASON_LEN]
        }
    );
    h = fnv_u64(h, size_of::<Trajectory>() as u64);
    h = fnv_u64(h, align_of::<Trajectory>() as u64);
    // Its fields are not listed here: its own version names their meaning.
    h = fnv_u64(h, slosh_reference::trajectory::TRAJECTORY_VERSION as u64);
    // The codes carried in the samples: two builds that disagree on one
    // must not connect.
    let codes = [
        replan_kind::REQUEST,
        replan_kind::ACCEPTED,
        replan_kind::REFUSED,
        replan_kind::CANCEL,
        Law::Tsmc as u32,
        Law::Smc as u32,
        Law::Lqr as u32,
        Law::Lmpc as u32,
    ];
    h = fnv_codes(h, &codes);
    h = fnv_codes(h, &control_kind::ALL);
    h = fnv_codes(h, &status_state::ALL);
    h
};

const fn fnv_codes(mut h: u64, codes: &[u32]) -> u64 {
    let mut i = 0;
    while i < codes.len() {
        h = fnv_u64(h, codes[i] as u64);
        i += 1;
    }
    h
}

/// The tag this process presents: [`LAYOUT_TAG`] in hex, or the value of
/// the hidden [`TAG_OVERRIDE_ENV`] test hook.
pub fn wire_tag() -> String {
    match std::env::var(TAG_OVERRIDE_ENV) {
        Ok(v) if !v.is_empty() => v,
        _ => format!("{LAYOUT_TAG:016x}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hash_separates_fields_and_values() {
        // The separator makes the split point matter.
        assert_ne!(
            fnv_bytes(fnv_bytes(FNV_OFFSET, b"ab"), b"c"),
            fnv_bytes(fnv_bytes(FNV_OFFSET, b"a"), b"bc")
        );
        assert_ne!(fnv_u64(FNV_OFFSET, 8), fnv_u64(FNV_OFFSET, 16));
    }

    #[test]
    fn samples_have_no_implicit_padding() {
        // Sum of field sizes equals the struct size: no padding bytes whose
        // content would be undefined on the wire.
        assert_eq!(size_of::<Chain>(), 7 * 8);
        assert_eq!(size_of::<Measurement>(), 8 + 8 + 32 + 16 + 8 + 56);
        assert_eq!(size_of::<Estimate>(), 8 + 8 + 3 * 32 + 56);
        assert_eq!(size_of::<Command>(), 8 + 8 + 4 + 4 + 16 + 16 + 8 + 56);
        assert_eq!(size_of::<Basis>(), 8 + 4 + 4 + 8 * 4 + 8 * 8);
        assert_eq!(
            size_of::<Actuation>(),
            8 + 8 + 16 + 16 + 8 + 4 + 4 + 56 + size_of::<Basis>()
        );
        assert_eq!(size_of::<Status>(), 8 + 8 + 4 * 4 + 8 + 8 + 4 + 4 + 8 + 8);
        assert_eq!(size_of::<Control>(), 8 + 8 + 4 + 4 + 8 + 8 + 8);
        assert_eq!(
            size_of::<ReplanMsg>(),
            3 * 8 + 2 * 4 + 16 + 8 * 40 + 4 * 8 + 8 + REPLAN_REASON_LEN
        );
    }

    #[test]
    fn tag_is_16_hex_digits() {
        let t = format!("{LAYOUT_TAG:016x}");
        assert_eq!(t.len(), 16);
        assert!(t.chars().all(|c| c.is_ascii_hexdigit()));
    }
}
