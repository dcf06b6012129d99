//! Stage parameters: one declaration gives the struct, its validation from a
//! pipeline file (per key, so errors point at the offending value) and the
//! documentation `pipeline stages` prints. Doc comments are written once.

use serde::de::DeserializeOwned;

/// One parameter as `pipeline stages` documents it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ParamDoc {
    pub name: &'static str,
    pub ty: &'static str,
    /// The default as a pipeline file would write it (`none` for an absent option),
    /// or `None` when the key is required.
    pub default: Option<String>,
    pub unit: &'static str,
    pub doc: String,
}

/// Why one parameter was rejected. `key` is `None` for errors about the table.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamError {
    pub key: Option<String>,
    pub message: String,
}

/// The values a pipeline file (plus `--set`) gives for one stage, key → TOML value.
pub type RawParams = indexmap::IndexMap<String, toml::Value>;

/// Implemented by [`stage_params!`]; stages never write this by hand.
pub trait Params: Sized + serde::Serialize + Send + Sync + 'static {
    fn from_raw(raw: &RawParams) -> Result<Self, ParamError>;
    fn docs() -> Vec<ParamDoc>;
    fn keys() -> Vec<&'static str>;
}

/// A default value as TOML-like text: `"laplace"`, `[]`, `1.0`, `none`.
pub fn show_default<T: serde::Serialize>(v: T) -> String {
    match serde_json::to_value(&v) {
        Ok(serde_json::Value::Null) => "none".into(),
        Ok(serde_json::Value::Number(n)) if n.is_f64() => {
            let x = n.as_f64().unwrap_or_default();
            if x == x.trunc() && x.abs() < 1e15 {
                format!("{x:.1}")
            } else {
                x.to_string()
            }
        }
        Ok(other) => other.to_string(),
        Err(_) => "?".into(),
    }
}

/// Decodes one value into the field's type, with a message that says what was expected.
pub fn decode_field<T: DeserializeOwned>(key: &str, value: &toml::Value, ty: &str) -> Result<T, ParamError> {
    T::deserialize(value.clone()).map_err(|e| ParamError {
        key: Some(key.to_string()),
        message: format!(
            "invalid value {} for parameter `{key}`: expected {}",
            short_value(value),
            expected_for(ty, e.message())
        ),
    })
}

fn expected_for(ty: &str, serde_msg: &str) -> String {
    // serde's own words are good for enums ("expected one of `ep`, `laplace`");
    // for plain types the Rust type name reads better.
    if serde_msg.contains("expected one of") || serde_msg.contains("unknown variant") {
        let s = serde_msg.trim();
        match s.find("expected") {
            Some(i) => s[i + "expected ".len()..].to_string(),
            None => s.to_string(),
        }
    } else {
        let t = ty.replace(' ', "");
        match t.as_str() {
            "f64" | "f32" => "a number".into(),
            "u64" | "u32" | "usize" => "a non-negative integer".into(),
            "i64" | "i32" => "an integer".into(),
            "bool" => "true or false".into(),
            "String" | "PathBuf" => "a string".into(),
            "Vec<String>" => "a list of strings".into(),
            "Vec<f64>" => "a list of numbers".into(),
            _ => format!("{t} ({})", serde_msg.trim()),
        }
    }
}

pub fn short_value(v: &toml::Value) -> String {
    let s = match v {
        toml::Value::String(s) => format!("{s:?}"),
        other => other.to_string(),
    };
    if s.len() > 40 {
        format!("{}…", &s[..40])
    } else {
        s
    }
}

/// Declares a stage's parameter struct.
///
/// ```ignore
/// stage_params! {
///     pub struct SplitParams {
///         /// Training rows: a count, or a fraction in (0, 1).
///         train: f64 = 0.5, unit "rows";
///         /// Column to stratify on.
///         stratify: Option<String> = None, unit "";
///         /// Required key: no default.
///         label: String, unit "";
///     }
/// }
/// ```
///
/// A struct may start with `..name: OtherParams;`: every parameter of another
/// kind's struct, flattened into this one (same keys in the pipeline file, same
/// documentation), so a list shared by two kinds is written once.
#[macro_export]
macro_rules! stage_params {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $( .. $flat:ident : $fty:ty ; )?
            $(
                $(#[doc = $doc:literal])*
                $field:ident : $ty:ty $(= $default:expr)? , unit $unit:literal;
            )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, serde::Serialize)]
        pub struct $name {
            $( #[serde(flatten)] pub $flat: $fty, )?
            $( $(#[doc = $doc])* pub $field: $ty, )*
        }

        impl $crate::pipeline::params::Params for $name {
            fn from_raw(raw: &$crate::pipeline::params::RawParams) -> Result<Self, $crate::pipeline::params::ParamError> {
                let keys = <Self as $crate::pipeline::params::Params>::keys();
                for key in raw.keys() {
                    if !keys.contains(&key.as_str()) {
                        let hint = $crate::pipeline::suggest::did_you_mean(key, &keys);
                        return Err($crate::pipeline::params::ParamError {
                            key: Some(key.clone()),
                            message: format!("unknown parameter `{key}`{hint}"),
                        });
                    }
                }
                Ok(Self {
                    $(
                        $flat: {
                            let inner = <$fty as $crate::pipeline::params::Params>::keys();
                            let sub: $crate::pipeline::params::RawParams =
                                raw.iter().filter(|(k, _)| inner.contains(&k.as_str())).map(|(k, v)| (k.clone(), v.clone())).collect();
                            <$fty as $crate::pipeline::params::Params>::from_raw(&sub)?
                        },
                    )?
                    $(
                        $field: match raw.get(stringify!($field)) {
                            Some(v) => $crate::pipeline::params::decode_field::<$ty>(stringify!($field), v, stringify!($ty))?,
                            None => {
                                let d: Option<$ty> = None $( .or(Some($default)) )?;
                                d.ok_or_else(|| $crate::pipeline::params::ParamError {
                                    key: None,
                                    message: format!("missing required parameter `{}` ({})", stringify!($field), stringify!($ty)),
                                })?
                            }
                        },
                    )*
                })
            }

            fn docs() -> Vec<$crate::pipeline::params::ParamDoc> {
                #[allow(unused_mut)]
                let mut docs: Vec<$crate::pipeline::params::ParamDoc> = Vec::new();
                $( docs.extend(<$fty as $crate::pipeline::params::Params>::docs()); )?
                docs.extend([$(
                    $crate::pipeline::params::ParamDoc {
                        name: stringify!($field),
                        ty: stringify!($ty),
                        default: None $( .or(Some($crate::pipeline::params::show_default::<$ty>($default))) )?,
                        unit: $unit,
                        doc: [$($doc),*].iter().map(|s: &&str| s.trim()).collect::<Vec<_>>().join(" "),
                    },
                )*]);
                docs
            }

            fn keys() -> Vec<&'static str> {
                #[allow(unused_mut)]
                let mut keys: Vec<&'static str> = Vec::new();
                $( keys.extend(<$fty as $crate::pipeline::params::Params>::keys()); )?
                keys.extend([$(stringify!($field)),*]);
                keys
            }
        }
    };
}
