"""teleid's command-line interface (click commands, one small module per command)."""
