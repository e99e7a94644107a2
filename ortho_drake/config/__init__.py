"""What a run is made of: the scenario schema and its loading, the tool, the shipped files."""
