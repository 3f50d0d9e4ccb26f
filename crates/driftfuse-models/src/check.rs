//! Specs checked where their types live (linfa's `ParamGuard`): each spec says what is wrong
//! with itself, at a key path relative to the spec ([`SpecError::path`]), before any data is
//! seen. A caller that read the spec from a file (the pipeline's TOML) only maps the path to
//! the file's span; it does not know the rules.
//!
//! What is checked here is everything a spec can get wrong on its own: a `poly_ls` term that
//! does not parse over the model's inputs, an SVR value out of range or given beside a search,
//! a search whose values or ranges cannot be searched, folds out of range, a fusion whose rule,
//! stacker and gate disagree. What needs the rest of the file (do the members exist, is a
//! feature listed twice) stays with the caller.

use std::fmt;

use crate::cv::CvSpec;
use crate::fusion::gate::GateSetting;
use crate::fusion::{FusionSpec, WeightRuleSpec};
use crate::poly_ls::{parse_term, PolyLsParams};
use crate::search::{SearchMethod, SearchSpec};
use crate::{ModelSpec, SvrSpec};

/// Most cross-validation folds a spec may ask for.
pub const MAX_FOLDS: usize = 1000;

/// One step of a key path inside a spec.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SpecKey {
    /// A table key.
    Key(&'static str),
    /// An array index.
    Index(usize),
}

/// What is wrong with a spec, where inside it (relative to the spec), and what to do.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message} (at `{}`)", PathText(.path))]
pub struct SpecError {
    /// Key path inside the spec, e.g. `terms[2]` or `search.cv.folds`.
    pub path: Vec<SpecKey>,
    /// What is wrong.
    pub message: String,
    /// What to do, where there is something to say.
    pub hint: Option<String>,
}

struct PathText<'a>(&'a [SpecKey]);

impl fmt::Display for PathText<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, k) in self.0.iter().enumerate() {
            match k {
                SpecKey::Key(s) if i == 0 => write!(f, "{s}")?,
                SpecKey::Key(s) => write!(f, ".{s}")?,
                SpecKey::Index(n) => write!(f, "[{n}]")?,
            }
        }
        Ok(())
    }
}

impl SpecError {
    fn at(path: &[SpecKey], message: impl Into<String>, hint: Option<String>) -> Self {
        SpecError {
            path: path.to_vec(),
            message: message.into(),
            hint,
        }
    }

    /// The same error with `prefix` before its path (a spec inside another).
    pub fn under(mut self, prefix: &[SpecKey]) -> Self {
        let mut path = prefix.to_vec();
        path.append(&mut self.path);
        self.path = path;
        self
    }
}

use SpecKey::{Index, Key};

impl PolyLsParams {
    /// Checks that every term parses over `inputs` (the model's feature names, or a stacker's
    /// member names), which `inputs_are` names for the hint ("the model's features").
    ///
    /// # Errors
    /// [`SpecError`] at `terms` (none given) or `terms[i]`.
    pub fn check_over(&self, inputs: &[String], inputs_are: &str) -> Result<(), SpecError> {
        if self.terms.is_empty() {
            return Err(SpecError::at(
                &[Key("terms")],
                "no terms",
                Some("list the terms, e.g. terms = [\"1\", \"T\"]".into()),
            ));
        }
        for (i, term) in self.terms.iter().enumerate() {
            if let Err(e) = parse_term(term, inputs) {
                return Err(SpecError::at(
                    &[Key("terms"), Index(i)],
                    e.to_string(),
                    Some(format!(
                        "terms multiply {inputs_are}: {}",
                        inputs.join(", ")
                    )),
                ));
            }
        }
        Ok(())
    }
}

/// `value` finite and above 0 (or at 0 where `zero_ok`).
fn positive(v: f64, zero_ok: bool) -> bool {
    v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0))
}

fn range_word(zero_ok: bool) -> &'static str {
    if zero_ok {
        "must be finite and >= 0"
    } else {
        "must be finite and > 0"
    }
}

fn check_folds(cv: &CvSpec, path: &[SpecKey]) -> Result<(), SpecError> {
    if cv.folds < 2 {
        return Err(SpecError::at(
            path,
            format!("need at least 2 folds, got {}", cv.folds),
            None,
        ));
    }
    if cv.folds > MAX_FOLDS {
        return Err(SpecError::at(
            path,
            format!("{} folds; at most {MAX_FOLDS}", cv.folds),
            None,
        ));
    }
    Ok(())
}

impl SearchSpec {
    /// Checks the values or ranges given (the others come from the data) and the folds.
    ///
    /// # Errors
    /// [`SpecError`] at `c`, `gamma`, `epsilon` (or an index in them), `candidates`, `seed` or
    /// `cv.folds`.
    pub fn check(&self) -> Result<(), SpecError> {
        let axes: [(&'static str, &Option<Vec<f64>>, bool); 3] = [
            ("c", &self.c, false),
            ("gamma", &self.gamma, false),
            ("epsilon", &self.epsilon, true),
        ];
        for (name, values, zero_ok) in axes {
            let Some(values) = values else { continue };
            if values.is_empty() {
                return Err(SpecError::at(
                    &[Key(name)],
                    "no values",
                    Some(
                        "give at least one value, or leave the key out for the data-driven grid"
                            .into(),
                    ),
                ));
            }
            for (i, &v) in values.iter().enumerate() {
                if !positive(v, zero_ok) {
                    return Err(SpecError::at(
                        &[Key(name), Index(i)],
                        format!("{v} {}", range_word(zero_ok)),
                        None,
                    ));
                }
            }
            if self.method == SearchMethod::Random && (values.len() != 2 || values[0] > values[1]) {
                return Err(SpecError::at(
                    &[Key(name)],
                    format!("random search takes a [low, high] range, got {values:?}"),
                    None,
                ));
            }
        }
        if self.method == SearchMethod::Random {
            match self.candidates {
                None => {
                    return Err(SpecError::at(
                        &[Key("candidates")],
                        "random search needs `candidates` and `seed`",
                        None,
                    ))
                }
                Some(0) => {
                    return Err(SpecError::at(
                        &[Key("candidates")],
                        "need at least one candidate",
                        None,
                    ))
                }
                Some(_) => {}
            }
            if self.seed.is_none() {
                return Err(SpecError::at(
                    &[Key("seed")],
                    "random search needs `candidates` and `seed`",
                    None,
                ));
            }
        }
        check_folds(&self.cv, &[Key("cv"), Key("folds")])
    }
}

impl SvrSpec {
    /// Checks the fixed values' ranges, that a search is not given beside them, and the search.
    ///
    /// # Errors
    /// [`SpecError`] at `c`, `gamma`, `epsilon`, `tol`, `cache_mib` or inside `search`.
    pub fn check(&self) -> Result<(), SpecError> {
        let fixed: [(&'static str, Option<f64>, bool); 4] = [
            ("c", self.c, false),
            ("gamma", self.gamma, false),
            ("epsilon", self.epsilon, true),
            ("tol", self.tol, false),
        ];
        for (name, v, zero_ok) in fixed {
            if let Some(v) = v {
                if !positive(v, zero_ok) {
                    return Err(SpecError::at(
                        &[Key(name)],
                        format!("{name} = {v} {}", range_word(zero_ok)),
                        None,
                    ));
                }
            }
        }
        if self.cache_mib == Some(0) {
            return Err(SpecError::at(
                &[Key("cache_mib")],
                "a kernel cache of 0 MiB",
                Some("leave it out for the default (256 MiB)".into()),
            ));
        }
        if let Some(search) = &self.search {
            let given = [
                ("c", self.c),
                ("gamma", self.gamma),
                ("epsilon", self.epsilon),
            ];
            if let Some((name, _)) = given.iter().find(|(_, v)| v.is_some()) {
                return Err(SpecError::at(
                    &[Key(name)],
                    format!("`{name}` is given beside `search`"),
                    Some(format!("put the values into search.{name} instead")),
                ));
            }
            search.check().map_err(|e| e.under(&[Key("search")]))?;
        }
        Ok(())
    }
}

/// Checks a fusion's own settings over members named `members`: its rule, stacker (a model over
/// the member outputs), gate and folds. Whether the members exist is the caller's to say.
///
/// # Errors
/// [`SpecError`] at `members`, `rule`, `stacker` (or inside it), `gate` or `cv.folds`.
pub fn check_fusion(
    members: &[String],
    rule: WeightRuleSpec,
    stacker: Option<&ModelSpec>,
    cv: &CvSpec,
    gate: &GateSetting,
) -> Result<(), SpecError> {
    if members.is_empty() {
        return Err(SpecError::at(
            &[Key("members")],
            "a fusion needs at least one member",
            None,
        ));
    }
    match (rule, stacker) {
        (WeightRuleSpec::Stacking, None) => {
            let quoted: Vec<String> = members.iter().map(|m| format!("\"{m}\"")).collect();
            return Err(SpecError::at(
                &[Key("rule")],
                "rule = \"stacking\" needs a `stacker` model",
                Some(format!(
                    "add stacker = {{ kind = \"poly_ls\", terms = [\"1\", {}] }}",
                    quoted.join(", ")
                )),
            ));
        }
        (r, Some(_)) if r != WeightRuleSpec::Stacking => {
            return Err(SpecError::at(
                &[Key("stacker")],
                format!(
                    "a stacker is only used with rule = \"stacking\", not \"{}\"",
                    r.name()
                ),
                Some("remove it".into()),
            ));
        }
        _ => {}
    }
    if let Some(stacker) = stacker {
        match stacker {
            ModelSpec::Fusion(_) => {
                return Err(SpecError::at(
                    &[Key("stacker")],
                    "a stacker cannot be a fusion",
                    Some("use poly_ls or svr over the member outputs".into()),
                ))
            }
            ModelSpec::PolyLs(p) => p
                .check_over(members, "the member outputs")
                .map_err(|e| e.under(&[Key("stacker")]))?,
            ModelSpec::Svr(s) => s.check().map_err(|e| e.under(&[Key("stacker")]))?,
        }
        if !gate.is_off() {
            return Err(SpecError::at(
                &[Key("gate")],
                "a stacking fusion cannot be gated: its stacker is a model over the member outputs, not weights",
                Some("remove `gate`, or use a weight rule such as \"simplex_ls\" or \"auto\"".into()),
            ));
        }
    }
    if let GateSetting::HalveAt(h) = gate {
        if !positive(*h, false) {
            return Err(SpecError::at(
                &[Key("gate")],
                format!(
                    "gate = {h}: the gate's scale is a positive number of training-range widths"
                ),
                Some("e.g. 0.25, \"auto\" or \"off\"".into()),
            ));
        }
    }
    check_folds(cv, &[Key("cv"), Key("folds")])
}

impl FusionSpec {
    /// Checks the fusion's settings ([`check_fusion`]) and each member's spec over its own
    /// features.
    ///
    /// # Errors
    /// As [`check_fusion`], or a member's error under `members[i].model`.
    pub fn check(&self) -> Result<(), SpecError> {
        let names: Vec<String> = self.members.iter().map(|m| m.name.clone()).collect();
        check_fusion(
            &names,
            self.rule,
            self.stacker.as_deref(),
            &self.cv,
            &self.gate,
        )?;
        for (i, m) in self.members.iter().enumerate() {
            m.model
                .check(&m.features)
                .map_err(|e| e.under(&[Key("members"), Index(i), Key("model")]))?;
        }
        Ok(())
    }
}

impl ModelSpec {
    /// Checks the spec of a model over `features` (its input names), before any data is seen.
    ///
    /// # Errors
    /// [`SpecError`] with the key path inside the spec.
    pub fn check(&self, features: &[String]) -> Result<(), SpecError> {
        match self {
            ModelSpec::PolyLs(p) => p.check_over(features, "the model's features"),
            ModelSpec::Svr(s) => s.check(),
            ModelSpec::Fusion(f) => f.check(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn each_spec_names_its_own_key() {
        let p = PolyLsParams {
            terms: names(&["1", "T", "X^2"]),
        };
        let e = p
            .check_over(&names(&["T"]), "the model's features")
            .unwrap_err();
        assert_eq!(e.path, [Key("terms"), Index(2)]);
        assert!(e.to_string().ends_with("(at `terms[2]`)"), "{e}");

        let svr = SvrSpec {
            c: Some(1.0),
            search: Some(SearchSpec::default()),
            ..SvrSpec::default()
        };
        assert_eq!(svr.check().unwrap_err().path, [Key("c")]);
        let mut search = SearchSpec::default();
        search.cv.folds = 1;
        search.gamma = Some(vec![0.1, -1.0]);
        let svr = SvrSpec {
            search: Some(search.clone()),
            ..SvrSpec::default()
        };
        assert_eq!(
            svr.check().unwrap_err().path,
            [Key("search"), Key("gamma"), Index(1)]
        );
        search.gamma = None;
        let svr = SvrSpec {
            search: Some(search),
            ..SvrSpec::default()
        };
        let e = svr.check().unwrap_err();
        assert_eq!(e.path, [Key("search"), Key("cv"), Key("folds")]);
        assert!(e.message.contains("at least 2 folds"), "{e}");
        assert!(SvrSpec::default().check().is_ok());
    }

    #[test]
    fn fusion_settings_disagreeing_are_refused_where_they_are_written() {
        let m = names(&["a", "b"]);
        let cv = CvSpec::default();
        let stacker = ModelSpec::PolyLs(PolyLsParams {
            terms: names(&["1", "a", "c"]),
        });
        let e = check_fusion(
            &m,
            WeightRuleSpec::Stacking,
            Some(&stacker),
            &cv,
            &GateSetting::Off,
        )
        .unwrap_err();
        assert_eq!(e.path, [Key("stacker"), Key("terms"), Index(2)]);
        assert!(e.hint.unwrap_or_default().contains("the member outputs"));
        let e =
            check_fusion(&m, WeightRuleSpec::Stacking, None, &cv, &GateSetting::Off).unwrap_err();
        assert_eq!(e.path, [Key("rule")]);
        let ok = ModelSpec::PolyLs(PolyLsParams {
            terms: names(&["1", "a"]),
        });
        let e = check_fusion(
            &m,
            WeightRuleSpec::Stacking,
            Some(&ok),
            &cv,
            &GateSetting::Auto,
        )
        .unwrap_err();
        assert_eq!(e.path, [Key("gate")]);
        assert!(check_fusion(
            &m,
            WeightRuleSpec::Stacking,
            Some(&ok),
            &cv,
            &GateSetting::Off
        )
        .is_ok());
        let e = check_fusion(&[], WeightRuleSpec::Equal, None, &cv, &GateSetting::Off).unwrap_err();
        assert_eq!(e.path, [Key("members")]);
    }
}
