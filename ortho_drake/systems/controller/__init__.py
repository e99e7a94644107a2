"""The controller's LeafSystems: the paper's control laws, attention and the safety supervisor."""
