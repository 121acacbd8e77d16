;; Imports two served versions of the skill package at once: refused at admission, both named.
(component
  (import "agentic-robotics:skill/types@0.1.0" (instance))
  (import "agentic-robotics:skill/tools@0.2.0" (instance))
)
