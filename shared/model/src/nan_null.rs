//! Reading back numbers that may be NaN. serde_json writes a non-finite
//! f64 as `null` (JSON has no NaN); these deserialisers read `null` back as
//! NaN, so a report of a run that diverged still reads typed. Use with
//! `#[serde(deserialize_with = "...")]`.

use serde::{Deserialize, Deserializer};

/// An f64, `null` read as NaN.
pub fn f64<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// A list of f64, each `null` read as NaN.
pub fn vec<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    let v = Vec::<Option<f64>>::deserialize(d)?;
    Ok(v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
}

/// A list of pairs of f64, each `null` read as NaN.
pub fn pairs<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[f64; 2]>, D::Error> {
    let v = Vec::<[Option<f64>; 2]>::deserialize(d)?;
    Ok(v.into_iter()
        .map(|p| p.map(|x| x.unwrap_or(f64::NAN)))
        .collect())
}

/// A pair of f64, each `null` read as NaN.
pub fn pair<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    Ok(<[Option<f64>; 2]>::deserialize(d)?.map(|x| x.unwrap_or(f64::NAN)))
}

#[cfg(test)]
mod tests {
    #[derive(serde::Deserialize, serde::Serialize)]
    struct T {
        #[serde(deserialize_with = "super::f64")]
        a: f64,
        #[serde(deserialize_with = "super::vec")]
        b: Vec<f64>,
        #[serde(deserialize_with = "super::pair")]
        c: [f64; 2],
    }

    #[test]
    fn nan_survives_a_json_round_trip() {
        let text = serde_json::to_string(&T {
            a: f64::NAN,
            b: vec![1.0, f64::NAN],
            c: [f64::INFINITY, 2.0],
        })
        .unwrap();
        assert_eq!(text, r#"{"a":null,"b":[1.0,null],"c":[null,2.0]}"#);
        let t: T = serde_json::from_str(&text).unwrap();
        assert!(t.a.is_nan() && t.b[1].is_nan() && t.c[0].is_nan());
        assert_eq!((t.b[0], t.c[1]), (1.0, 2.0));
    }
}
