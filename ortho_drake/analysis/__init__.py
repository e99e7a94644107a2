"""What a trial and a study measure: metrics, paired statistics, figures."""
