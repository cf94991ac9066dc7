//! `topics.md`: every topic and service of the two nodes and the fleet learner, with its type
//! and QoS, from the typed endpoint lists their shells create them from
//! (`egtqc_node::endpoints`, `sim_bridge::endpoints`, `egtqc_ros::lifecycle::ENDPOINTS`; the
//! nodes' tests hold the lists to what the shells create).

use egtqc_ros::endpoints::{durability, history, reliability, Endpoint};

use super::markdown::{cell, code, generated_note, table};

/// The page.
pub fn render() -> String {
    let mut out = String::from("# Topics and services\n\n");
    out.push_str(&generated_note());
    out.push_str(
        "Names as the nodes use them: `~/name` is private (`/egtqc_policy/status`), and every \
         name can be remapped (`--ros-args -r from:=to`); a namespace (`__ns`) moves the \
         relative and private ones. A name in `<…>` is one a robot file or the model gives. \
         The QoS is what the node creates the endpoint with; a publisher whose reliability \
         is reliable and which sits in the control loop never waits for a slow subscriber \
         (the sample is counted as not sent instead).\n\n",
    );
    let lifecycle = egtqc_ros::lifecycle::ENDPOINTS;
    let sections: [(&str, &str, Vec<Endpoint>); 3] = [
        (
            "egtqc_policy (`egtqc_node`)",
            "A managed node: the lifecycle's services and event topic are at the end.",
            [&egtqc_node::endpoints::POLICY[..], &lifecycle[..]].concat(),
        ),
        (
            "sim_bridge",
            "A managed node: the lifecycle's services and event topic are at the end.",
            [&sim_bridge::endpoints::BRIDGE[..], &lifecycle[..]].concat(),
        ),
        (
            "egtqc_learner",
            "The fleet's learner (not a managed node).",
            egtqc_node::endpoints::LEARNER.to_vec(),
        ),
    ];
    for (title, note, endpoints) in sections {
        out.push_str(&format!("## {title}\n\n{note}\n\n"));
        out.push_str(&endpoint_table(&endpoints));
        out.push('\n');
    }
    out.push_str(&lifecycle_note());
    out
}

/// One row per endpoint.
fn endpoint_table(endpoints: &[Endpoint]) -> String {
    let rows: Vec<Vec<String>> = endpoints
        .iter()
        .map(|e| {
            let qos = (e.qos)();
            let history = e.history.map_or_else(|| history(&qos), str::to_string);
            let doc = if e.when.is_empty() {
                cell(e.doc)
            } else {
                format!("{} *({})*", cell(e.doc), cell(e.when))
            };
            vec![
                code(e.name),
                e.role.describe().to_string(),
                code(e.type_name),
                reliability(&qos).to_string(),
                durability(&qos).to_string(),
                history,
                doc,
            ]
        })
        .collect();
    table(
        &[
            "name",
            "role",
            "type",
            "reliability",
            "durability",
            "history",
            "what",
        ],
        &rows,
    )
}

/// Where the lifecycle's behaviour is described.
fn lifecycle_note() -> String {
    "The lifecycle services follow `rcl_lifecycle`: `ros2 lifecycle set /egtqc_policy \
     configure` works as with any managed node; what each transition does is in \
     `egtqc_node --help` and `sim_bridge --help` ([the command line](cli.md#the-node-binaries)).\n"
        .to_string()
}
