// An agent loop against the live planner: plan the next subtask, act (scripted here: the second
// subtask fails once, as when the action model's R falls below the threshold), re-plan on the
// failure, and go on until the planner says done.
//
//	EVENTKG_PLANNER_URL=http://127.0.0.1:8300 go run ./examples/agentloop
package main

import (
	"context"
	"fmt"
	"os"
	"strings"

	eventkg "github.com/vln-eventkg/vln-eventkg/clients/go"
)

func main() {
	url := os.Getenv("EVENTKG_PLANNER_URL")
	if url == "" {
		url = eventkg.DefaultPlannerURL
	}
	task := "Put a heated apple in the fridge."
	if len(os.Args) > 1 {
		task = os.Args[1]
	}
	planner := eventkg.NewPlanner(url)
	ctx := context.Background()
	act := func(step, attempt int) bool { return !(step == 1 && attempt == 0) } // the scripted action model

	var history []eventkg.Subtask
	for step := 0; step < 30; step++ {
		req := eventkg.PlanRequest{Task: task, History: history, Mode: eventkg.PlanS, Dataset: eventkg.Alfred, Policy: eventkg.PolicyKG}
		plan, err := planner.PlanNext(ctx, req)
		if err != nil {
			fail(err)
		}
		var failures []eventkg.Subtask
		for attempt := 0; plan.Subtask != nil && !act(step, attempt); attempt++ {
			fmt.Printf("step %d: failed  %s\n", step, plan.Subtask.Text)
			failures = append(failures, *plan.Subtask)
			plan, err = planner.Replan(ctx, eventkg.ReplanRequest{Task: task, History: history, Mode: req.Mode,
				Dataset: req.Dataset, Policy: req.Policy, FailedSubtask: failures[len(failures)-1],
				EarlierFailures: failures[:len(failures)-1], Reason: "r_below_threshold"})
			if err != nil {
				fail(err)
			}
			next := "(done)"
			if plan.Subtask != nil {
				next = plan.Subtask.Text
			}
			fmt.Printf("step %d: replanned -> %s\n", step, next)
		}
		if plan.Done || plan.Subtask == nil {
			fmt.Printf("done after %d subtasks\n", len(history))
			return
		}
		s := plan.Subtask
		action := ""
		if s.Action != nil {
			action = *s.Action
		}
		fmt.Printf("step %d: done    %s [%s %s]\n", step, s.Text, action, strings.Join(s.Args, ", "))
		history = append(history, *s)
	}
	fail(fmt.Errorf("no end after 30 steps"))
}

func fail(err error) {
	fmt.Fprintln(os.Stderr, err)
	os.Exit(1)
}
