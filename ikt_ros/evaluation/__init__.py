"""The paper's evaluation protocols, metrics, plots and reports."""
