;; Built against a newer major of the skill package: refused at admission with the versions named.
(component
  (import "agentic-robotics:skill/registry@1.0.0" (instance))
)
