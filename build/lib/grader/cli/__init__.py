"""The command line (typer + rich): turns the library's errors into messages and exit codes."""
