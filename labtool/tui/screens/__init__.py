"""The screens of the labtool TUI (one module each)."""
