"""Reports: statistics over seeds, the paper's claims as verdicts, tables, figures and renders."""
