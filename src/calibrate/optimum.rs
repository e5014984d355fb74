//! Stage 4: the optimum inside the cube (one target's level set, or the Derringer-Suich
//! desirability of several), and the desirability charts.

use super::*;

impl Chain<'_> {
    /// The optimum (actual units, by symbol) and the predictions there, per response.
    pub(super) fn optimise(
        &mut self,
        analyses: &[Analysis],
        chosen: &[String],
        ranges: &[(f64, f64)],
    ) -> anyhow::Result<Optimum> {
        let goals: Vec<Goal> = self
            .responses
            .iter()
            .zip(&self.targets)
            .zip(analyses)
            .map(|((r, &target), an)| {
                let (ylo, yhi) = an.model.response_range;
                let m = goal_margin(*r);
                Goal::Target {
                    target,
                    low: ylo.min(target - m),
                    high: yhi.max(target + m),
                    weight_low: 1.0,
                    weight_high: 1.0,
                }
            })
            .collect();
        let req = OptimizeRequest {
            goal: goals[0],
            within: Some(1.0),
            starts: 100,
            seed: self.cfg.scene().simulation.seed,
            prefer: None,
        };
        let joint: Vec<JointGoal> = analyses
            .iter()
            .zip(&goals)
            .map(|(a, g)| JointGoal {
                model: &a.model,
                goal: *g,
                importance: 1.0,
            })
            .collect();
        let (coded, predicted, desirability, rule, json) = if self.responses.len() == 1 {
            let rep = optimize(&analyses[0].model, &req)?;
            (
                rep.chosen.coded.clone(),
                vec![rep.chosen.predicted],
                rep.chosen.desirability,
                rep.rule.clone(),
                serde_json::to_value(&rep)?,
            )
        } else {
            let rep = optimize_joint(&joint, &req)?;
            (
                rep.chosen.coded.clone(),
                rep.chosen.predicted.clone(),
                rep.chosen.desirability,
                rep.rule.clone(),
                serde_json::to_value(&rep)?,
            )
        };
        let optimum: BTreeMap<String, f64> = chosen
            .iter()
            .zip(&coded)
            .zip(ranges)
            .map(|((f, c), r)| (f.clone(), coded_to_actual(*c, r.0, r.1)))
            .collect();
        if self.responses.len() > 1 {
            for i in 0..chosen.len() {
                for j in i + 1..chosen.len() {
                    desirability_chart(
                        &joint,
                        i,
                        j,
                        &coded,
                        &self
                            .charts
                            .join(format!("desirability_{}_{}.png", chosen[i], chosen[j])),
                    )?;
                }
            }
        }
        self.md.push_str(&format!(
            "## 4. Optimisation\n\nPredicted {} at {}; overall desirability {desirability:.4}{}. Rule: {rule}.\n\n",
            self.responses
                .iter()
                .zip(&predicted)
                .map(|(r, p)| format!("{} {p:.3} {}", r.column(), r.unit()))
                .collect::<Vec<_>>()
                .join(", "),
            optimum
                .iter()
                .map(|(k, v)| format!("{k} = {v:.4}"))
                .collect::<Vec<_>>()
                .join(", "),
            if self.responses.len() > 1 {
                " (Derringer-Suich: the geometric mean of the responses' target desirabilities, equal importances; charts `charts/desirability_*.png`)"
            } else {
                ""
            }
        ));
        let edge: Vec<&String> = chosen
            .iter()
            .zip(&coded)
            .filter(|(_, c)| c.abs() > 0.999)
            .map(|(f, _)| f)
            .collect();
        let named = chosen
            .iter()
            .zip(&coded)
            .map(|(f, c)| format!("{f} = {c:+.3}"))
            .collect::<Vec<_>>()
            .join(", ");
        self.judge(
            "optimisation",
            "the optimum lies inside the design region",
            edge.is_empty(),
            if edge.is_empty() {
                format!("coded {named}")
            } else {
                format!(
                    "{} at the edge of the cube (coded {named}): the targets may lie outside the ranges, or the surface's pull toward the edge is noise",
                    edge.iter().map(|f| f.as_str()).collect::<Vec<_>>().join(", ")
                )
            },
        );
        self.md.push('\n');
        self.stages.push(serde_json::json!({"stage": "optimisation", "report": json, "optimum": optimum, "predicted": self.responses.iter().map(|r| r.name()).zip(&predicted).collect::<BTreeMap<_, _>>()}));
        Ok(Optimum {
            actual: optimum,
            coded,
            predicted,
        })
    }
}

/// Contour chart of the overall desirability over factors `i` and `j` (coded, the others
/// held at the optimum's values), with the optimum marked.
fn desirability_chart(
    goals: &[JointGoal],
    i: usize,
    j: usize,
    optimum: &[f64],
    path: &Path,
) -> anyhow::Result<()> {
    let m = goals[0].model;
    let f = |x: &[f64]| {
        let mut p = optimum.to_vec();
        p[i] = x[i];
        p[j] = x[j];
        let y: Vec<f64> = goals.iter().map(|g| g.model.predict(&p)).collect();
        crate::doe::optimize::overall_desirability(goals, &y).1
    };
    crate::doe::charts::contour_of(
        &crate::doe::charts::ContourSpec {
            title: "overall desirability",
            factors: &m.factors,
            extents: &m.design_extent,
            ranges: m.ranges.as_deref(),
            target: None,
            mark: Some(optimum),
        },
        &f,
        i,
        j,
        0.0,
        &[],
        path,
    )?;
    Ok(())
}
