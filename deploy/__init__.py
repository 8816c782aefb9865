"""The default configs, stacks, vehicles, profiles, trajectories and Zenoh configs, shipped as
package data; schemas/resources.py finds them (a path that exists wins)."""
