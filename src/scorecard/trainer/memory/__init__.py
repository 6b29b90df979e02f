"""The scorecard memory method: selection and online labels, the training runtime, the deployed
policy, and the jobs that run a deployment (an evaluation, a fleet, a site). Its learned heads
are part of the agent's network (`scorecard.trainer.memory_heads`).

It talks to memory only through `scorecard.client`, never to the service's internals; the
studies of it (`scorecard.studies`) are never imported here."""
