//! `vlca param get|set|save|list`.

use anyhow::Result;
use clap::{Args, Subcommand};
use vlca_host::client;
use vlca_host::error::exit;
use vlca_host::HostError;
use vlca_protocol::{ParamId, ParamInfo, WhileEnabled, PARAMS};

use super::{print_json, Ctx};

/// Parameter subcommands.
#[derive(Subcommand, Debug, Clone)]
pub enum ParamCommand {
    /// Read a parameter.
    Get(GetArgs),
    /// Write a parameter (range-checked by the node; a refusal exits with code 6).
    Set(SetArgs),
    /// Save the parameters to the node's persistent storage.
    Save(NodeArg),
    /// List every parameter with unit, range and when it may change (no bus needed).
    List,
}

/// The node.
#[derive(Args, Debug, Clone)]
pub struct NodeArg {
    /// Node id.
    #[arg(long, short, default_value_t = 1)]
    pub node: u8,
}

/// `param get`.
#[derive(Args, Debug, Clone)]
pub struct GetArgs {
    /// Parameter name (see `vlca param list`) or number.
    pub name: String,
    #[command(flatten)]
    node: NodeArg,
}

/// `param set`.
#[derive(Args, Debug, Clone)]
pub struct SetArgs {
    /// Parameter name or number.
    pub name: String,
    /// New value in the parameter's SI unit.
    #[arg(allow_negative_numbers = true)]
    pub value: f32,
    #[command(flatten)]
    node: NodeArg,
}

/// When a parameter may change, from the protocol's table (`ParamInfo::read_only` and
/// `while_enabled`): the `may_change` token of `vlca param list --json` and the text column.
pub fn may_change(p: &ParamInfo) -> (&'static str, &'static str) {
    if p.read_only {
        return ("never", "never (read-only)");
    }
    match p.while_enabled {
        WhileEnabled::Never => ("while_disabled", "while disabled"),
        WhileEnabled::Any => ("any_time", "any time"),
        WhileEnabled::LowerOnly => ("lower_while_enabled", "any time; only lower while enabled"),
    }
}

fn param(name: &str) -> Result<ParamId, HostError> {
    ParamId::from_name(name)
        .or_else(|| name.parse::<u8>().ok().and_then(ParamId::from_u8))
        .ok_or_else(|| {
            HostError::Input(format!(
                "unknown parameter `{name}` (see `vlca param list`)"
            ))
        })
}

/// Runs a parameter command.
pub fn run(ctx: &Ctx, c: ParamCommand) -> Result<i32> {
    match c {
        ParamCommand::List => {
            let rows: Vec<serde_json::Value> = PARAMS
                .iter()
                .map(|p| {
                    serde_json::json!({
                        "id": p.id.number(), "name": p.name, "unit": p.unit, "min": p.min,
                        "max": p.max, "read_only": p.read_only,
                        "while_enabled": match p.while_enabled {
                            WhileEnabled::Never => "never",
                            WhileEnabled::Any => "any",
                            WhileEnabled::LowerOnly => "lower_only",
                        },
                        "may_change": may_change(p).0,
                        "doc": p.doc,
                    })
                })
                .collect();
            if ctx.json {
                print_json(&serde_json::Value::Array(rows));
            } else {
                println!(
                    "{:>3}  {:<24} {:<10} {:>12} {:>12}  {:<34}  doc",
                    "id", "name", "unit", "min", "max", "may change"
                );
                for p in PARAMS.iter() {
                    println!(
                        "{:>3}  {:<24} {:<10} {:>12} {:>12}  {:<34}  {}",
                        p.id.number(),
                        p.name,
                        p.unit,
                        p.min,
                        p.max,
                        may_change(p).1,
                        p.doc
                    );
                }
            }
        }
        ParamCommand::Get(a) => {
            let id = param(&a.name)?;
            let node = client::node_id(a.node.node)?;
            let mut bus = ctx.open()?;
            let ans = client::param_read(bus.as_mut(), node, id)?;
            if ctx.json {
                print_json(
                    &serde_json::json!({"node": node.raw(), "name": id.name(), "value": ans.value, "unit": id.info().unit}),
                );
            } else {
                println!("{} = {} {}", id.name(), ans.value, id.info().unit);
            }
        }
        ParamCommand::Set(a) => {
            let id = param(&a.name)?;
            let node = client::node_id(a.node.node)?;
            let mut bus = ctx.open()?;
            let ans = client::param_write(bus.as_mut(), node, id, a.value)?;
            if ctx.json {
                print_json(
                    &serde_json::json!({"node": node.raw(), "name": id.name(), "value": ans.value, "status": "accepted"}),
                );
            } else {
                println!(
                    "{} = {} {} (accepted)",
                    id.name(),
                    ans.value,
                    id.info().unit
                );
            }
        }
        ParamCommand::Save(a) => {
            let node = client::node_id(a.node)?;
            let mut bus = ctx.open()?;
            client::param_save(bus.as_mut(), node)?;
            if ctx.json {
                print_json(&serde_json::json!({"node": node.raw(), "saved": true}));
            } else {
                println!("node {node}: parameters saved");
            }
        }
    }
    Ok(exit::OK)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_parameter_says_when_it_may_change() {
        let token = |id: ParamId| may_change(id.info()).0;
        assert_eq!(token(ParamId::ForceKp), "any_time");
        assert_eq!(token(ParamId::CurrentKp), "while_disabled");
        assert_eq!(token(ParamId::CurrentLimitA), "lower_while_enabled");
        assert_eq!(token(ParamId::CurrentOffsetA), "never");
        for p in PARAMS.iter() {
            assert!(!may_change(p).1.is_empty(), "{}", p.name);
        }
    }
}
