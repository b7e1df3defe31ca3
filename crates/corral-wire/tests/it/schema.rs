//! The message definitions in `docs/protocol.md` (the ```` ```rust wire-schema ```` blocks) are
//! the contract for clients outside Rust. This module parses them and decodes generated
//! messages with nothing but the schema and the encoding rules of the document; the result must
//! equal serde's own view of the message (`serde_json::to_value`), field names included, and use
//! every byte. A field added, removed, renamed, reordered or retyped in Rust without the document
//! following fails here.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::LazyLock;

use corral_wire::encode;
use proptest::prelude::*;
use serde_json::{Map, Value};

use crate::strategies::message;

const PROTOCOL_MD: &str = include_str!("../../../../docs/protocol.md");
const FENCE: &str = "```rust wire-schema";

#[derive(Debug, Clone)]
enum Ty {
    U8,
    U16,
    U32,
    U64,
    F64,
    Bool,
    String,
    Vec(Box<Ty>),
    Option(Box<Ty>),
    Array(Box<Ty>, usize),
    Named(String),
}

#[derive(Debug)]
enum Shape {
    Unit,
    Newtype(Ty),
    Struct(Vec<(String, Ty)>),
}

#[derive(Debug)]
enum Decl {
    Struct(Vec<(String, Ty)>),
    Enum(Vec<(String, Shape)>),
}

type Schema = BTreeMap<String, Decl>;

/// The text of every schema block of the document, concatenated.
fn schema_source() -> String {
    let mut out = String::new();
    let mut inside = false;
    for line in PROTOCOL_MD.lines() {
        if inside {
            if line.trim_start().starts_with("```") {
                inside = false;
            } else {
                out.push_str(line);
                out.push('\n');
            }
        } else if line.trim() == FENCE {
            inside = true;
        }
    }
    assert!(!inside, "unterminated {FENCE} block");
    out
}

fn tokenize(source: &str) -> Vec<String> {
    let mut tokens = Vec::new();
    for line in source.lines() {
        let line = line.split("//").next().unwrap_or("");
        let mut chars = line.chars().peekable();
        while let Some(&c) = chars.peek() {
            if c.is_whitespace() {
                chars.next();
            } else if c.is_alphanumeric() || c == '_' {
                let mut word = String::new();
                while let Some(&c) = chars.peek() {
                    if !(c.is_alphanumeric() || c == '_') {
                        break;
                    }
                    word.push(c);
                    chars.next();
                }
                tokens.push(word);
            } else if "{}()<>[];:,=".contains(c) {
                tokens.push(c.to_string());
                chars.next();
            } else {
                panic!("unexpected character {c:?} in the schema: {line}");
            }
        }
    }
    tokens
}

struct Parser {
    tokens: Vec<String>,
    at: usize,
}

impl Parser {
    fn peek(&self) -> Option<&str> {
        self.tokens.get(self.at).map(String::as_str)
    }

    fn next(&mut self) -> String {
        let token = self.tokens.get(self.at).cloned();
        self.at += 1;
        token.unwrap_or_else(|| panic!("schema ends early"))
    }

    fn expect(&mut self, want: &str) {
        let got = self.next();
        assert_eq!(
            got,
            want,
            "schema: expected {want:?} at token {}",
            self.at - 1
        );
    }

    fn eat(&mut self, want: &str) -> bool {
        let hit = self.peek() == Some(want);
        if hit {
            self.at += 1;
        }
        hit
    }

    fn ty(&mut self) -> Ty {
        if self.eat("[") {
            let element = self.ty();
            self.expect(";");
            let len = self.next().parse().expect("array length");
            self.expect("]");
            return Ty::Array(Box::new(element), len);
        }
        let name = self.next();
        match name.as_str() {
            "u8" => Ty::U8,
            "u16" => Ty::U16,
            "u32" => Ty::U32,
            "u64" => Ty::U64,
            "f64" => Ty::F64,
            "bool" => Ty::Bool,
            "String" => Ty::String,
            "Vec" | "Option" => {
                self.expect("<");
                let inner = Box::new(self.ty());
                self.expect(">");
                if name == "Vec" {
                    Ty::Vec(inner)
                } else {
                    Ty::Option(inner)
                }
            }
            _ => Ty::Named(name),
        }
    }

    fn fields(&mut self) -> Vec<(String, Ty)> {
        self.expect("{");
        let mut fields = Vec::new();
        while !self.eat("}") {
            let name = self.next();
            self.expect(":");
            fields.push((name, self.ty()));
            self.eat(",");
        }
        fields
    }

    fn schema(&mut self) -> Schema {
        let mut schema = Schema::new();
        while self.peek().is_some() {
            let keyword = self.next();
            let name = self.next();
            let decl = match keyword.as_str() {
                "struct" => Decl::Struct(self.fields()),
                "enum" => {
                    self.expect("{");
                    let mut variants = Vec::new();
                    while !self.eat("}") {
                        let variant = self.next();
                        let shape = if self.eat("(") {
                            let inner = self.ty();
                            self.expect(")");
                            Shape::Newtype(inner)
                        } else if self.peek() == Some("{") {
                            Shape::Struct(self.fields())
                        } else {
                            Shape::Unit
                        };
                        self.expect("=");
                        let tag: usize = self.next().parse().expect("variant tag");
                        assert_eq!(tag, variants.len(), "{name}::{variant}: tags count from 0");
                        variants.push((variant, shape));
                        self.eat(",");
                    }
                    Decl::Enum(variants)
                }
                other => panic!("schema: expected struct or enum, found {other:?}"),
            };
            assert!(
                schema.insert(name.clone(), decl).is_none(),
                "{name} declared twice"
            );
        }
        schema
    }
}

static SCHEMA: LazyLock<Schema> = LazyLock::new(parse_schema);

fn parse_schema() -> Schema {
    let source = schema_source();
    assert!(
        source.contains("enum Message"),
        "no {FENCE} block defines Message"
    );
    Parser {
        tokens: tokenize(&source),
        at: 0,
    }
    .schema()
}

/// Decodes bytes by the schema alone, into the shape serde_json gives the Rust value:
/// structs are objects, `None` is null, `Some(x)` is `x`, unit variants are their name,
/// other variants `{ name: content }`, non-finite floats null.
struct Walker<'a> {
    schema: &'a Schema,
    bytes: &'a [u8],
    at: usize,
}

impl Walker<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let end = self.at + N;
        let chunk = self.bytes.get(self.at..end).ok_or("ran out of bytes")?;
        self.at = end;
        Ok(chunk.try_into().map_err(|_| "slice")?)
    }

    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take()?))
    }

    fn value(&mut self, ty: &Ty) -> Result<Value, String> {
        Ok(match ty {
            Ty::U8 => Value::from(self.take::<1>()?[0]),
            Ty::U16 => Value::from(u16::from_le_bytes(self.take()?)),
            Ty::U32 => Value::from(u32::from_le_bytes(self.take()?)),
            Ty::U64 => Value::from(self.u64()?),
            Ty::F64 => Value::from(f64::from_le_bytes(self.take()?)),
            Ty::Bool => match self.take::<1>()?[0] {
                0 => Value::Bool(false),
                1 => Value::Bool(true),
                other => return Err(format!("bool {other}")),
            },
            Ty::String => {
                let len = usize::try_from(self.u64()?).map_err(|e| e.to_string())?;
                let end = self.at.checked_add(len).ok_or("length overflows")?;
                let raw = self.bytes.get(self.at..end).ok_or("string past the end")?;
                self.at = end;
                Value::String(String::from_utf8(raw.to_vec()).map_err(|e| e.to_string())?)
            }
            Ty::Vec(element) => {
                let len = self.u64()?;
                (0..len)
                    .map(|_| self.value(element))
                    .collect::<Result<_, _>>()?
            }
            Ty::Option(inner) => match self.take::<1>()?[0] {
                0 => Value::Null,
                1 => self.value(inner)?,
                other => return Err(format!("option tag {other}")),
            },
            Ty::Array(element, len) => (0..*len)
                .map(|_| self.value(element))
                .collect::<Result<_, _>>()?,
            Ty::Named(name) => self.named(name)?,
        })
    }

    fn fields(&mut self, fields: &[(String, Ty)]) -> Result<Value, String> {
        let mut object = Map::new();
        for (name, ty) in fields {
            object.insert(name.clone(), self.value(ty)?);
        }
        Ok(Value::Object(object))
    }

    fn named(&mut self, name: &str) -> Result<Value, String> {
        let schema = self.schema;
        match schema
            .get(name)
            .ok_or(format!("{name} is not in the schema"))?
        {
            Decl::Struct(fields) => self.fields(fields),
            Decl::Enum(variants) => {
                let tag = u32::from_le_bytes(self.take()?);
                let (variant, shape) = variants
                    .get(tag as usize)
                    .ok_or(format!("{name}: no variant {tag}"))?;
                let content = match shape {
                    Shape::Unit => return Ok(Value::String(variant.clone())),
                    Shape::Newtype(ty) => self.value(ty)?,
                    Shape::Struct(fields) => self.fields(fields)?,
                };
                Ok(Value::Object(Map::from_iter([(variant.clone(), content)])))
            }
        }
    }
}

fn walk(schema: &Schema, bytes: &[u8]) -> Result<Value, String> {
    let header = bytes.get(..2).ok_or("no header")?;
    if header != corral_wire::PROTOCOL_VERSION.to_le_bytes() {
        return Err(format!("header {header:?}"));
    }
    let mut walker = Walker {
        schema,
        bytes,
        at: 2,
    };
    let value = walker.named("Message")?;
    if walker.at != bytes.len() {
        return Err(format!("{} bytes left over", bytes.len() - walker.at));
    }
    Ok(value)
}

fn referenced(ty: &Ty, out: &mut BTreeSet<String>) {
    match ty {
        Ty::Vec(inner) | Ty::Option(inner) | Ty::Array(inner, _) => referenced(inner, out),
        Ty::Named(name) => {
            out.insert(name.clone());
        }
        _ => {}
    }
}

/// Every declared type is used, and every used type is declared.
#[test]
fn schema_is_closed() {
    let schema = &*SCHEMA;
    let mut used = BTreeSet::from(["Message".to_owned()]);
    for decl in schema.values() {
        let fields: Vec<&Ty> = match decl {
            Decl::Struct(fields) => fields.iter().map(|(_, ty)| ty).collect(),
            Decl::Enum(variants) => variants
                .iter()
                .flat_map(|(_, shape)| match shape {
                    Shape::Unit => Vec::new(),
                    Shape::Newtype(ty) => vec![ty],
                    Shape::Struct(fields) => fields.iter().map(|(_, ty)| ty).collect(),
                })
                .collect(),
        };
        for ty in fields {
            referenced(ty, &mut used);
        }
    }
    let declared: BTreeSet<String> = schema.keys().cloned().collect();
    assert_eq!(declared, used);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1024))]

    #[test]
    fn schema_decodes_every_message_as_serde_sees_it(message in message()) {
        let bytes = encode(&message).unwrap();
        let walked = walk(&SCHEMA, &bytes);
        prop_assert_eq!(walked, Ok(serde_json::to_value(&message).unwrap()));
    }
}
