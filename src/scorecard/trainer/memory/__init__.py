"""The scorecard memory of the agent: heads, selection, training and deployment hooks.

It talks to memory only through `scorecard.client`, never to the service's internals."""
