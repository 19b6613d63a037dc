//! Recording a run to a file (placeholder until it lands).
