"""What a person sees: the scene in Meshcat and the browser's controls."""
