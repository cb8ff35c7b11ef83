"""The widgets of the labtool TUI (one module each, each with its DEFAULT_CSS)."""
