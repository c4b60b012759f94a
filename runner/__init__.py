"""The only package that talks to SUMO: session, plugin, batches and the command line."""
