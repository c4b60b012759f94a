"""The SUMO side: session, the stepping core, the plugin, scripted manoeuvres, single and packed cut-in runs, plug on a network."""
